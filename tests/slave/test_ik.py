"""PSM IK: reaches reachable poses, respects joint and rate limits."""

import numpy as np
import pytest

from hal.models.description import load_arm
from services.slave.ik import PsmIK


@pytest.fixture(scope="module")
def ik():
    return PsmIK(load_arm("psm"), max_joint_speed=np.full(6, 100.0))


def test_reaches_random_reachable_poses(ik):
    # Seed 8: targets are FK of random q inside the limits (away from the wrist limits);
    # start 0.05 rad / 5 mm away; 8 iterations reach 1e-7 m and 1e-6 rad.
    rng = np.random.default_rng(8)
    lo, hi = ik.qmin * 0.7, ik.qmax * 0.7
    lo[2], hi[2] = 0.08, 0.2
    for _ in range(30):
        q_true = rng.uniform(lo, hi)
        p, R = ik.forward(q_true)
        q0 = q_true + rng.normal(scale=0.05, size=6) * np.array([1, 1, 0.1, 1, 1, 1])
        res = ik.solve(q0, p, R, dt_s=1.0, iterations=8)
        assert res.position_error_m < 1e-7
        assert res.rotation_error_rad < 1e-6


def test_rate_and_joint_limits(ik):
    slow = PsmIK(load_arm("psm"), max_joint_speed=np.full(6, 1.0))
    q0 = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    p, R = slow.forward(np.array([0.5, 0.3, 0.15, 0.2, 0.1, 0.0]))
    res = slow.solve(q0, p, R, dt_s=0.001)
    assert res.limited
    assert np.all(np.abs(res.q - q0) <= 1.0 * 0.001 + 1e-12)
    far = ik.solve(q0, np.array([0.0, 0.0, -1.0]), R, dt_s=1.0)  # beyond the insertion limit
    assert np.all(far.q >= ik.qmin - 1e-12) and np.all(far.q <= ik.qmax + 1e-12)
    assert far.position_error_m > 0.1


def test_the_jacobian_call_places_the_tool_frame_the_solver_reads(ik):
    """The solver takes the tool pose from ``data.oMf`` after computeFrameJacobian in
    LOCAL_WORLD_ALIGNED (one kinematics pass per iteration): that pose must be the forward
    kinematics at the Jacobian's q, bit for bit, whatever data held before (seed 4)."""
    import pinocchio as pin

    from services.slave.ik import LWA

    rng = np.random.default_rng(4)
    lo, hi = ik.qmin, ik.qmax
    for _ in range(200):
        q_before, q = rng.uniform(lo, hi), rng.uniform(lo, hi)
        pin.framesForwardKinematics(ik.model, ik.data, q_before)  # leave data elsewhere
        pin.computeFrameJacobian(ik.model, ik.data, q, ik.tool_id, LWA)
        placed = ik.data.oMf[ik.tool_id].homogeneous.copy()
        p, R = ik.forward(q)
        assert np.array_equal(placed[:3, 3], p) and np.array_equal(placed[:3, :3], R)


def test_a_non_finite_target_holds_the_joints_instead_of_a_nan_setpoint():
    # Review finding: np.maximum passes NaN, so a NaN target became a NaN q_hold that
    # every later solve started from (no real input reaches it: they are validated).
    from hal.models.description import load_arm
    from services.slave.ik import PsmIK

    ik = PsmIK(load_arm("psm"))
    q0 = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    res = ik.solve(q0, np.array([np.nan, 0.0, 0.0]), np.eye(3), 0.001)
    assert np.array_equal(res.q, q0) and res.limited and res.position_error_m == np.inf
