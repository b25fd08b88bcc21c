"""Momentum observer of the external joint torque, eqs. (5)–(7) with the signs fixed.

    r_k = K_I [ p_k − p_0 − Σ_j ( τ_j + Cᵀ(q_j, q̇_j) q̇_j − g(q_j) + r_{j} ) Δt ]

with p = B(q) q̇ and τ the commanded joint torque, so that ṙ = K_I (τ_ext − r): r is τ_ext
seen through a first-order filter of bandwidth K_I. With robot dynamics
B q̈ + C q̇ + g = τ + τ_ext and τ_ext = Jᵀ f_h, the hand force is f̂_h = (Jᵀ)^# r.

Computed in its incremental form, r_k = r_{k−1} + α (ê_k − r_{k−1}) with
ê_k = (p_k − p_{k−1}) / Δt − (τ + Cᵀ q̇ − g) the external torque the momentum balance
shows over the tick. The sum above is this with α = K_I Δt (forward Euler, kept at the
nominal period), which overshoots once K_I Δt > 1 and diverges past 2: at K_I = 300 /s a
gap of 3.4 ms in the measurements (a missed real-time deadline) would swing f̂_h past the
true force, and the torque law feeds on f̂_h. So α = min(K_I Δt, 1): r moves towards ê_k,
never past it; after a long gap it is the external torque the momentum balance shows
over the gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from services.compiled import kernel, kernel_array
from services.master.dynamics import DynamicsTerms
from services.small_linalg import damped_solve_of

Vec = NDArray[np.float64]


@dataclass
class MomentumObserver:
    """Discrete momentum observer.

    Attributes:
        gain_per_s: K_I, the observer bandwidth in [1/s] (same on every joint).
        n: Number of joints.
    """

    gain_per_s: float
    n: int
    residual: Vec = field(init=False)
    _p_prev: Vec | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.residual = np.zeros(self.n)

    def reset(self) -> None:
        """Forget the history (the next update starts again from r = 0)."""
        self._p_prev = None
        self.residual = np.zeros(self.n)

    def update(self, terms: DynamicsTerms, qd: Vec, tau_commanded: Vec, dt_s: float) -> Vec:
        """Advance one tick and return r (n,) ≈ τ_ext in [N m].

        Args:
            terms: Dynamics at the measured (q, q̇) of this tick.
            qd: Measured joint velocity (n,).
            tau_commanded: Joint torque (n,) commanded over the previous tick, in [N m].
            dt_s: Tick period in [s].
        """
        qd_c, tau_c = kernel_array(qd), kernel_array(tau_commanded)
        n = self.n
        if qd_c.shape != (n,) or tau_c.shape != (n,) or terms.B.shape != (n, n):
            # The kernel indexes without bounds checks: a wrong shape must stop here.
            raise ValueError(
                f"qd {qd_c.shape}, tau_commanded {tau_c.shape}, B {terms.B.shape}: "
                f"expected ({n},), ({n},) and ({n}, {n})"
            )
        p = np.empty(n)
        first = self._p_prev is None
        p_prev = p if first else self._p_prev
        dt_s = float(dt_s)  # an int would be another kernel specialisation
        alpha = min(self.gain_per_s * dt_s, 1.0)
        residual = np.empty(n)
        _observer_step(
            terms.B, qd_c, p_prev, tau_c, terms.coriolis_T_qd, terms.g, self.residual, dt_s,
            alpha, first, p, residual,
        )  # fmt: skip
        self._p_prev = p
        if not first:
            self.residual = residual
        return self.residual

    @staticmethod
    def cartesian_force(terms: DynamicsTerms, residual: Vec, damping: float = 1e-6) -> Vec:
        """f̂_h (3,) in [N] from r: damped least-squares solution of Jᵀ f = r."""
        r = kernel_array(residual)
        n = terms.J.shape[1]
        if r.shape != (n,) or terms.J.shape != (3, n):
            # The kernel indexes without bounds checks: a wrong shape must stop here.
            raise ValueError(f"residual {r.shape}, J {terms.J.shape}: expected ({n},) and (3, {n})")
        return damped_solve_of(terms.J, damping, r)


@kernel
def _observer_step(B, qd, p_prev, tau, ct, g, r, dt, alpha, first, p, r_new):  # type: ignore[no-untyped-def]
    """One step of :meth:`MomentumObserver.update`, compiled (numba): p = B q̇ into ``p``,
    and unless ``first``, r + α (ê − r) into ``r_new`` with ê = (p − p_prev)/Δt −
    (τ + Cᵀq̇ − g). One call instead of eight numpy operations on 7-vectors per 1 kHz tick."""
    n = qd.shape[0]
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += B[i, k] * qd[k]
        p[i] = acc
    if first:
        return
    for i in range(n):
        shown = (p[i] - p_prev[i]) / dt - (tau[i] + ct[i] - g[i])
        r_new[i] = r[i] + alpha * (shown - r[i])
