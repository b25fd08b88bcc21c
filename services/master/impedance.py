"""Model-based impedance rendering on the MTM, eqs. (2)–(4) of the paper.

Target behaviour at the handle: M ẍ + D ẋ = f_h + f_vf (M = 1.5 I kg, D = 0). With robot
dynamics B q̈ + n(q, q̇) = τ + Jᵀ f_h the law

    a_d = M⁻¹ (f̂_h + f_vf − D ẋ)
    v   = J^# (a_d − J̇ q̇) + (I − J^# J) v_0
    τ   = B v + n − Jᵀ f̂_h

makes q̈ = v when f̂_h = f_h, hence ẍ = a_d. The null-space acceleration v_0 damps the
joints that do not move the handle point (the MTM wrist) so they stay where the hand
holds them; their gravity is compensated through n.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.master.dynamics import DynamicsTerms
from services.master.linalg3 import damped_gram_inverse

Vec = NDArray[np.float64]


@functools.cache
def _identity(n: int) -> Vec:
    """I (n, n), read-only: built once per size rather than at every 1 kHz tick."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


@dataclass(frozen=True)
class ImpedanceParams:
    """Rendered impedance.

    Attributes:
        mass_kg: m of M = m I, in [kg] (paper: 1.5).
        damping_n_s_per_m: d of D = d I, in [N s/m] (paper: 0).
        null_damping_per_s: Decay rate of the null-space joint velocities, in [1/s].
        pinv_damping: Damping of the Jacobian pseudo-inverse near singularities, in [m²].
    """

    mass_kg: float = 1.5
    damping_n_s_per_m: float = 0.0
    null_damping_per_s: float = 20.0
    pinv_damping: float = 1e-6


def impedance_torque(
    terms: DynamicsTerms,
    qd: Vec,
    f_h_hat_n: Vec,
    f_vf_n: Vec,
    params: ImpedanceParams,
) -> Vec:
    """Joint torque (n,) in [N m] rendering the target impedance at the handle point.

    Args:
        terms: Dynamics at the measured state.
        qd: Measured joint velocity (n,).
        f_h_hat_n: Estimated hand force (3,) in [N], base frame.
        f_vf_n: Fixture force (3,) in [N], base frame.
        params: The rendered impedance.
    """
    tau_free, tau_per_fixture = impedance_torque_split(terms, qd, f_h_hat_n, f_vf_n, params)
    return tau_free + tau_per_fixture


def impedance_torque_split(
    terms: DynamicsTerms,
    qd: Vec,
    f_h_hat_n: Vec,
    f_vf_n: Vec,
    params: ImpedanceParams,
) -> tuple[Vec, Vec]:
    """The torque of :func:`impedance_torque` as (without the fixture (n,), the fixture's
    share (n,)), both in [N m]; the law is linear in f_vf, so α f_vf takes α of the share
    (the master scales the fixture down this way when the joints would saturate)."""
    J = terms.J  # (3, n)
    a_free = (f_h_hat_n - params.damping_n_s_per_m * terms.xdot_m_per_s) / params.mass_kg
    J_pinv = J.T @ damped_gram_inverse(J, params.pinv_damping)  # (n, 3)
    null = _identity(J.shape[1]) - J_pinv @ J
    B = terms.B
    v = J_pinv @ (a_free - terms.Jdot_qd) + null @ (-params.null_damping_per_s * qd)
    tau_free = B @ v + terms.nle - J.T @ f_h_hat_n
    tau_fixture = B @ (J_pinv @ (f_vf_n / params.mass_kg))
    return tau_free, tau_fixture
