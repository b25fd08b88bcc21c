"""Momentum observer of the external joint torque, eqs. (5)–(7) with the signs fixed.

    r_k = K_I [ p_k − p_0 − Σ_j ( τ_j + Cᵀ(q_j, q̇_j) q̇_j − g(q_j) + r_{j} ) Δt ]

with p = B(q) q̇ and τ the commanded joint torque, so that ṙ = K_I (τ_ext − r): r is τ_ext
seen through a first-order filter of bandwidth K_I. With robot dynamics
B q̈ + C q̇ + g = τ + τ_ext and τ_ext = Jᵀ f_h, the hand force is f̂_h = (Jᵀ)^# r.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from services.master.dynamics import DynamicsTerms
from services.master.linalg3 import damped_gram_inverse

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
    _integral: Vec = field(init=False, repr=False)
    _p0: Vec | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.residual = np.zeros(self.n)
        self._integral = np.zeros(self.n)

    def reset(self) -> None:
        """Forget the history (e.g. after a gap in the measurements)."""
        self._p0 = None
        self.residual = np.zeros(self.n)
        self._integral = np.zeros(self.n)

    def update(self, terms: DynamicsTerms, qd: Vec, tau_commanded: Vec, dt_s: float) -> Vec:
        """Advance one tick and return r (n,) ≈ τ_ext in [N m].

        Args:
            terms: Dynamics at the measured (q, q̇) of this tick.
            qd: Measured joint velocity (n,).
            tau_commanded: Joint torque (n,) commanded over the previous tick, in [N m].
            dt_s: Tick period in [s].
        """
        p = terms.B @ qd
        if self._p0 is None:
            self._p0 = p
            return self.residual
        self._integral += (tau_commanded + terms.coriolis_T_qd - terms.g + self.residual) * dt_s
        self.residual = self.gain_per_s * (p - self._p0 - self._integral)
        return self.residual

    @staticmethod
    def cartesian_force(terms: DynamicsTerms, residual: Vec, damping: float = 1e-6) -> Vec:
        """f̂_h (3,) in [N] from r: damped least-squares solution of Jᵀ f = r."""
        J = terms.J
        return damped_gram_inverse(J, damping) @ (J @ residual)
