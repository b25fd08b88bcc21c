"""The fixture force law rendered on the master, and the energy it stores.

Both the master (which applies the force at 1 kHz) and the engine (which predicts the
cost of a new command) call these functions, so the energy the tank pays for is the
energy of exactly the spring that is rendered, saturation included.

Fixture command in master space: attraction point x_d, stiffness k ≥ 0 acting through a
projector P onto the constrained axes (K_vf = k P), damping D_vf = 2 sqrt(m k) P
(critically damped per constrained axis). The damper acts on −ẋ (desired velocity 0),
so it only dissipates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.vec3 import norm3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]


@dataclass(frozen=True)
class SpringLimits:
    """Saturations of the rendered fixture force.

    Attributes:
        max_spring_force_n: Largest spring force magnitude ‖k P x̃‖, in [N].
        max_damping_force_n: Largest damping force magnitude ‖D ẋ‖, in [N].
        max_stiffness_n_per_m: Largest stiffness k accepted, in [N/m].
    """

    max_spring_force_n: float = 8.0
    max_damping_force_n: float = 4.0
    max_stiffness_n_per_m: float = 800.0


@dataclass(frozen=True)
class RenderedForce:
    """What one tick of fixture rendering produced.

    Attributes:
        force_n: Force applied to the master handle (3,), in [N], master base frame.
        spring_energy_j: Potential V of the (saturated) spring at this x, in [J].
        damping_power_w: Power dissipated by the damper ẋᵀ f_damp ≥ 0, in [W].
    """

    force_n: Vec3
    spring_energy_j: float
    damping_power_w: float


def damping_gain(stiffness_n_per_m: float, mass_kg: float) -> float:
    """Critical damping d = 2 sqrt(m k), in [N s/m]."""
    return 2.0 * math.sqrt(max(stiffness_n_per_m, 0.0) * mass_kg)


def spring_energy(stiffness_n_per_m: float, rho_m: float, max_force_n: float) -> float:
    """Potential in [J] of a spring of stiffness k stretched by ρ, saturated at ``max_force_n``.

    Beyond the saturation stretch r_s = F_max / k the potential grows linearly, so the
    saturated force is still its exact gradient and the energy accounting stays exact.
    """
    k = max(stiffness_n_per_m, 0.0)
    if k == 0.0:
        return 0.0
    r_s = max_force_n / k
    if rho_m <= r_s:
        return 0.5 * k * rho_m * rho_m
    return 0.5 * k * r_s * r_s + max_force_n * (rho_m - r_s)


def render_fixture_force(
    x_m: Vec3,
    xdot_m_per_s: Vec3,
    x_d_m: Vec3,
    projector: Mat3,
    stiffness_n_per_m: float,
    mass_kg: float,
    limits: SpringLimits,
) -> RenderedForce:
    """f_vf = sat(k P x̃) − sat(d P ẋ), with x̃ = x_d − x, all in the master base frame.

    Args:
        x_m: Handle position (3,) in [m].
        xdot_m_per_s: Handle velocity (3,) in [m/s].
        x_d_m: Attraction point (3,) in [m].
        projector: P (3, 3), symmetric, onto the constrained axes.
        stiffness_n_per_m: k in [N/m], clipped to [0, max_stiffness].
        mass_kg: Rendered mass m used for critical damping, in [kg].
        limits: Force and stiffness saturations.
    """
    k = min(max(stiffness_n_per_m, 0.0), limits.max_stiffness_n_per_m)
    e = projector @ (x_d_m - x_m)  # (3,) constrained error
    rho = norm3(e)
    f_spring = k * e
    f_mag = k * rho
    if f_mag > limits.max_spring_force_n:
        f_spring = f_spring * (limits.max_spring_force_n / f_mag)
    v_c = projector @ xdot_m_per_s  # (3,) constrained velocity
    f_damp = damping_gain(k, mass_kg) * v_c
    d_mag = norm3(f_damp)
    if d_mag > limits.max_damping_force_n:
        f_damp = f_damp * (limits.max_damping_force_n / d_mag)
    return RenderedForce(
        force_n=f_spring - f_damp,
        spring_energy_j=spring_energy(k, rho, limits.max_spring_force_n),
        damping_power_w=float(f_damp @ v_c),
    )
