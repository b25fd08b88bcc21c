"""The fixture force law rendered on the master, and the energy it stores.

Both the master (which applies the force at 1 kHz) and the engine (which predicts the
cost of a new command) call these functions, so the energy the tank pays for is the
energy of exactly the spring that is rendered, saturation included.

Fixture command in master space: attraction point x_d, stiffness k ≥ 0 acting through a
projector P onto the constrained axes (K_vf = k P), damping D_vf = d P with
d = max(2 sqrt(m k), d_min) (critically damped per constrained axis; d_min is the tank's
charging damper, see charging.py). The damper acts on −ẋ (desired velocity
0), so it only dissipates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from services.compiled import kernel, kernel_array
from services.small_linalg import norm3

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

    def __post_init__(self) -> None:
        # Floats once, here: an int reaching the kernel is another numba specialisation.
        for name in ("max_spring_force_n", "max_damping_force_n", "max_stiffness_n_per_m"):
            object.__setattr__(self, name, float(getattr(self, name)))


class RenderedForce(NamedTuple):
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


def command_damping(
    stiffness_n_per_m: float, mass_kg: float, floor_n_s_per_m: float = 0.0
) -> float:
    """The damping d [N s/m] a command asks for: critical at ``stiffness_n_per_m``, and at
    least ``floor_n_s_per_m`` (the tank's charging damper, :mod:`charging`)."""
    return max(damping_gain(stiffness_n_per_m, mass_kg), floor_n_s_per_m)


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
    min_damping_n_s_per_m: float = 0.0,
) -> RenderedForce:
    """f_vf = sat(k P x̃) − sat(d P ẋ), with x̃ = x_d − x, all in the master base frame,
    d = max(2 sqrt(m k), ``min_damping_n_s_per_m``).

    Args:
        x_m: Handle position (3,) in [m].
        xdot_m_per_s: Handle velocity (3,) in [m/s].
        x_d_m: Attraction point (3,) in [m].
        projector: P (3, 3), symmetric, onto the constrained axes.
        stiffness_n_per_m: k in [N/m], clipped to [0, max_stiffness].
        mass_kg: Rendered mass m used for critical damping, in [kg].
        limits: Force and stiffness saturations.
        min_damping_n_s_per_m: Least damping on the constrained axes, in [N s/m] (a
            command's charging damper, charging.py; non-finite or negative
            counts as 0).
    """
    # float(): an int stiffness would be another kernel specialisation, compiled here.
    k = float(min(max(stiffness_n_per_m, 0.0), limits.max_stiffness_n_per_m))
    force = np.empty(3)
    x, xdot, x_d, P = (kernel_array(a) for a in (x_m, xdot_m_per_s, x_d_m, projector))
    if x.shape != (3,) or xdot.shape != (3,) or x_d.shape != (3,) or P.shape != (3, 3):
        # The kernel indexes without bounds checks: a wrong shape must stop here.
        raise ValueError(
            f"x_m {x.shape}, xdot_m_per_s {xdot.shape}, x_d_m {x_d.shape}, projector "
            f"{P.shape}: expected (3,), (3,), (3,) and (3, 3)"
        )
    d_min = float(min_damping_n_s_per_m)
    if not (d_min > 0.0 and math.isfinite(d_min)):
        d_min = 0.0  # (the kernel's saturation would make inf damping 0 · inf = NaN)
    rho, power = _render(
        x, xdot, x_d, P, k, command_damping(k, mass_kg, d_min),
        limits.max_spring_force_n, limits.max_damping_force_n, force,
    )  # fmt: skip
    return RenderedForce(
        force_n=force,
        spring_energy_j=spring_energy(k, rho, limits.max_spring_force_n),
        damping_power_w=power,
    )


@kernel
def _render(x, xdot, x_d, P, k, d_gain, max_spring_n, max_damping_n, force):  # type: ignore[no-untyped-def]
    """The law of :func:`render_fixture_force` for gains ``k``, ``d_gain`` already
    chosen, compiled (numba: through numpy, ~8 µs of dispatch per 1 kHz tick for 3-vectors);
    writes f_vf into ``force`` (3,), returns (ρ = ‖P x̃‖ [m], damper power ≥ 0 [W])."""
    e = np.empty(3)  # P x̃, the constrained error
    v = np.empty(3)  # P ẋ, the constrained velocity
    for i in range(3):
        e[i] = P[i, 0] * (x_d[0] - x[0]) + P[i, 1] * (x_d[1] - x[1]) + P[i, 2] * (x_d[2] - x[2])
        v[i] = P[i, 0] * xdot[0] + P[i, 1] * xdot[1] + P[i, 2] * xdot[2]
    rho = norm3(e)
    f_mag = k * rho
    s_spring = max_spring_n / f_mag if f_mag > max_spring_n else 1.0
    d_mag = d_gain * norm3(v)
    s_damp = max_damping_n / d_mag if d_mag > max_damping_n else 1.0
    power = 0.0
    for i in range(3):
        f_damp = d_gain * v[i] * s_damp
        force[i] = k * e[i] * s_spring - f_damp
        power += f_damp * v[i]
    return rho, power
