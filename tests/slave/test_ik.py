"""PSM IK: reaches reachable poses, respects joint and rate limits."""

import itertools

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


@pytest.mark.parametrize(("joint", "beyond"), [(0, 0.2), (2, -0.02), (5, -0.15)])
def test_a_joint_measured_beyond_its_limit_walks_back_at_its_rate_limit(joint, beyond):
    # Review finding: a start beyond a limit (the decoder accepts 10 % of the range past
    # it) was clamped onto the limit in one tick: yaw 1.8 rad jumped 0.21 rad, 106× its
    # rate limit. Every tick now moves each joint by at most its step (1e-12 of round-off)
    # and the joint comes back monotonically, never further out.
    slow = PsmIK(load_arm("psm"), max_joint_speed=SPEED)
    q = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    q[joint] = (slow.qmax if beyond > 0 else slow.qmin)[joint] + beyond
    p, R = slow.forward(q)
    step = SPEED * 0.001
    outside = [abs(beyond)]
    for _ in range(20):
        res = slow.solve(q, p + np.array([0.0, 0.0, 1e-5]), R, dt_s=0.001)
        assert np.all(np.abs(res.q - q) <= step + 1e-12)
        q = res.q
        limit = slow.qmax[joint] if beyond > 0 else slow.qmin[joint]
        outside.append(abs(q[joint] - limit) if (q[joint] - limit) * beyond > 0 else 0.0)
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(outside))
    assert outside[-1] < outside[0] - 10 * step[joint]  # it is coming back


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


@pytest.mark.parametrize(
    ("q", "p", "R"),
    [
        (np.zeros(6), np.zeros(3), np.eye(2)),
        (np.zeros(6), np.zeros(3), np.eye(4)),
        (np.zeros(6), np.zeros(3), np.zeros(9)),
        (np.zeros(6), np.zeros(2), np.eye(3)),
        (np.zeros(5), np.zeros(3), np.eye(3)),
    ],
)
def test_wrong_shapes_are_refused_before_the_kernels_index_them(ik, q, p, R):
    # The compiled iteration has no bounds checks: a (2, 2) target read past its end.
    with pytest.raises(ValueError, match="expected"):
        ik.solve(q, p, R, 0.001)


SPEED = np.array((2.0, 2.0, 0.3, 4.0, 4.0, 4.0))  # SlaveConfig's default rate limits


def test_an_unreachable_orientation_costs_orientation_not_tip_position():
    # Review finding: with the tip target fixed and the hand turning about the tool's y
    # axis past the wrist's stop (1 rad/s, to 2 rad), the weighted 6-D solve gave up
    # 6 mm of tip position from this pose (15 mm from others) for orientation.
    import pinocchio as pin

    from hal.models.description import load_arm
    from services.slave.ik import PsmIK

    ik = PsmIK(load_arm("psm"), max_joint_speed=SPEED)
    q = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    p0, R0 = ik.forward(q)
    worst_m = worst_rad = 0.0
    for k in range(2000):  # 2 s at 1 kHz
        res = ik.solve(q, p0, R0 @ pin.exp3(np.array([0.0, 1.0, 0.0]) * min(k * 1e-3, 2.0)), 1e-3)
        q = res.q
        worst_m = max(worst_m, res.position_error_m)
        worst_rad = max(worst_rad, res.rotation_error_rad)
    assert worst_rad > 0.3  # the orientation was indeed out of reach
    assert worst_m < 1e-3  # the tip stayed within 1 mm of its target (0.5 mm measured)


def test_far_targets_converge_along_rate_scaled_steps_without_chatter():
    # Review finding: far targets (random pairs within 80 % of the joint ranges, seed 1)
    # left 41 of 100 in a full-rate limit cycle at 500 Hz: each joint was clipped to its
    # rate on its own, bending the step. Steps are now scaled as a whole. 30 pairs, 3 s each.
    from hal.models.description import load_arm
    from services.slave.ik import PsmIK

    desc = load_arm("psm")
    ik = PsmIK(desc, max_joint_speed=SPEED)
    rng = np.random.default_rng(1)
    lo, hi = desc.qmin * 0.8, desc.qmax * 0.8
    lo[2], hi[2] = 0.05, 0.22  # insertion [m]
    converged = chattering = 0
    for _ in range(30):
        q, (p, R) = rng.uniform(lo, hi), ik.forward(rng.uniform(lo, hi))
        steps = []
        for _ in range(3000):
            res = ik.solve(q, p, R, 1e-3)
            steps.append(res.q - q)
            q = res.q
            ratio = np.abs(steps[-1]) / (SPEED * 1e-3)
            assert ratio.max() <= 1.0 + 1e-9  # within the rate limits, every tick
        converged += res.position_error_m < 1e-6 and res.rotation_error_rad < 1e-5
        last = np.array(steps[-200:])
        chattering += np.abs(last).sum(axis=0).max() > 1e-3 and res.position_error_m > 1e-6
    assert chattering <= 1 and converged >= 24  # (was 41 of 100 chattering, 54 converged)


@pytest.mark.parametrize(
    ("joint", "q0", "sign"),
    [
        (0, [1.55, 0.2, 0.15, 0.3, 0.0, 0.0], +1),  # outer yaw towards its stop
        (1, [0.1, 0.9, 0.15, 0.3, 0.0, 0.0], +1),  # outer pitch towards its stop
        (2, [0.1, 0.2, 0.005, 0.3, 0.0, 0.0], -1),  # withdrawn to the remote centre
    ],
)
def test_a_tip_target_beyond_a_positioning_joints_stop_does_not_swing_the_wrist(joint, q0, sign):
    # Diff review: with yaw or pitch at its stop, the position task fell to the wrist (a
    # lever of ~9 mm), which swung to its own stops: 0.8–2.4 rad of jaw rotation for a
    # few mm of tip position. The target here moves 20 mm past the stop at 50 mm/s.
    from hal.models.description import load_arm
    from services.slave.ik import PsmIK

    ik = PsmIK(load_arm("psm"), max_joint_speed=SPEED)
    q = np.array(q0)
    p0, R0 = ik.forward(q)
    step = np.zeros(6)
    step[joint] = 1e-3 * sign
    direction = ik.forward(q + step)[0] - p0
    direction /= np.linalg.norm(direction)
    worst_rad = 0.0
    for k in range(1500):
        res = ik.solve(q, p0 + direction * min(k * 5e-5, 0.02), R0, 1e-3)
        q = res.q
        worst_rad = max(worst_rad, res.rotation_error_rad)
    assert res.limited and res.position_error_m > 1e-3  # the stop was reached [m]
    assert worst_rad < 0.15  # the jaws kept their orientation [rad] (0.000 measured)
