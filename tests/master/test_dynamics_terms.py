"""The master's dynamics terms against finite differences of its own kinematics."""

from __future__ import annotations

import numpy as np

from hal.models import load_arm
from services.master.dynamics import ArmDynamics

SEED = 5
H = 1e-6  # finite-difference step along q̇, [s]
RTOL_FD = 1e-5  # central differences: O(h²) truncation plus round-off / h


def test_handle_velocity_and_jdot_qdot_match_finite_differences() -> None:
    dyn = ArmDynamics(load_arm("mtm"))
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        q = rng.uniform(-0.8, 0.8, dyn.n)
        qd = rng.uniform(-1.5, 1.5, dyn.n)
        terms = dyn.terms(q, qd)
        np.testing.assert_allclose(terms.xdot_m_per_s, terms.J @ qd, rtol=1e-12, atol=1e-14)
        after = dyn.terms(q + H * qd, qd)
        before = dyn.terms(q - H * qd, qd)
        # Position along the motion: x(q + h q̇) − x(q − h q̇) ≈ 2 h J q̇.
        np.testing.assert_allclose(
            (after.x_m - before.x_m) / (2 * H), terms.J @ qd, rtol=RTOL_FD, atol=1e-9
        )
        # J̇ q̇ = d/dt (J) q̇ along the motion.
        jdot_qd = (after.J - before.J) @ qd / (2 * H)
        scale = max(1.0, float(np.abs(jdot_qd).max()))
        np.testing.assert_allclose(terms.Jdot_qd, jdot_qd, rtol=RTOL_FD, atol=RTOL_FD * scale)
