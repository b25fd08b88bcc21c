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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.compiled import kernel, kernel_array
from services.master.dynamics import DynamicsTerms
from services.small_linalg import cho_solve3, cholesky3, gram3

Vec = NDArray[np.float64]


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

    def __post_init__(self) -> None:
        # Floats once, here: an int reaching the kernel is another numba specialisation,
        # compiled at that 1 kHz call.
        for name in ("mass_kg", "damping_n_s_per_m", "null_damping_per_s", "pinv_damping"):
            object.__setattr__(self, name, float(getattr(self, name)))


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
    n = terms.J.shape[1]
    tau_free, tau_fixture = np.empty(n), np.empty(n)
    p = params
    qd_c, f_h_c, f_vf_c = (kernel_array(a) for a in (qd, f_h_hat_n, f_vf_n))
    t = terms
    got = (
        qd_c.shape, f_h_c.shape, f_vf_c.shape, t.B.shape, t.J.shape, t.nle.shape,
        t.Jdot_qd.shape, t.xdot_m_per_s.shape,
    )  # fmt: skip
    want = ((n,), (3,), (3,), (n, n), (3, n), (n,), (3,), (3,))
    if got != want:
        # The kernel indexes without bounds checks: a wrong shape must stop here.
        raise ValueError(
            "qd, f_h_hat_n, f_vf_n and the terms' B, J, nle, Jdot_qd, xdot_m_per_s have "
            f"shapes {got}; expected {want}"
        )
    _torque_split(
        terms.B, terms.nle, terms.J, terms.Jdot_qd, terms.xdot_m_per_s, qd_c, f_h_c, f_vf_c,
        p.mass_kg, p.damping_n_s_per_m, p.null_damping_per_s, p.pinv_damping,
        tau_free, tau_fixture,
    )  # fmt: skip
    return tau_free, tau_fixture


@kernel
def _torque_split(  # type: ignore[no-untyped-def]
    B, nle, J, Jdot_qd, xdot, qd, f_h, f_vf, mass, damping, null_damping, pinv_damping,
    tau_free, tau_fixture,
):  # fmt: skip
    """The law, compiled (numba), into ``tau_free`` and ``tau_fixture`` (n,).

    With J^# = Jᵀ (J Jᵀ + λ I)⁻¹ and w = −k_null q̇ the null-space acceleration,
    v = J^# (a_free − J̇ q̇) + (I − J^# J) w = w + J^# (a_free − J̇ q̇ − J w): one 3×3
    factorisation and two solves instead of the n × n null-space projector. Numpy spent
    ~13 µs of dispatch per tick on these 3- and 7-vectors.
    """
    n = J.shape[1]
    A = np.empty((3, 3))
    L = np.empty((3, 3))
    gram3(J, pinv_damping, A)
    cholesky3(A, L)
    w = np.empty(n)
    for j in range(n):
        w[j] = -null_damping * qd[j]
    b = np.empty(3)
    c = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * w[j]
        b[i] = (f_h[i] - damping * xdot[i]) / mass - Jdot_qd[i] - acc
        c[i] = f_vf[i] / mass
    cho_solve3(L, b, b)
    cho_solve3(L, c, c)
    v = np.empty(n)
    u = np.empty(n)
    for j in range(n):
        v[j] = w[j] + J[0, j] * b[0] + J[1, j] * b[1] + J[2, j] * b[2]
        u[j] = J[0, j] * c[0] + J[1, j] * c[1] + J[2, j] * c[2]
    for a in range(n):
        acc_v = 0.0
        acc_u = 0.0
        for k in range(n):
            acc_v += B[a, k] * v[k]
            acc_u += B[a, k] * u[k]
        tau_free[a] = acc_v + nle[a] - (J[0, a] * f_h[0] + J[1, a] * f_h[1] + J[2, a] * f_h[2])
        tau_fixture[a] = acc_u
