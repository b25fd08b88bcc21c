"""PSM inverse kinematics: tool-tip pose → joint positions, with joint and rate limits.

Newton steps on pinocchio's frame Jacobian, warm-started from the current joints (at
1 kHz the target moves little, so one to three iterations converge). The tip position comes
first: each step solves the position error, and the orientation error only within what
leaves the position unchanged (the null space of the position Jacobian). When a target is
beyond a joint limit, that joint is frozen at the limit and the others carry on, so an
unreachable orientation (a wrist at its stop) costs orientation, never tip position; a
weighted 6-D solve had given up to 15 mm of tip position for it. The orientation task is
capped and damped (see :data:`ORIENTATION_STEP_RAD`). The step of a tick is
then scaled as a whole to the joint rate limits (scaling each joint apart bends the path,
and far targets chattered at 500 Hz), so a jump of the target never becomes a jump of the
arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from hal.models.description import ArmDescription
from hal.models.pinocchio_model import build_model, frame_ids

Vec = NDArray[np.float64]
Mat3 = NDArray[np.float64]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class IKResult:
    """Joint solution and how good it is.

    Attributes:
        q: Joint positions (n,) after limits, [rad] / [m].
        position_error_m: ‖p(q) − p_target‖ in [m].
        rotation_error_rad: Angle of R(q)ᵀ R_target in [rad].
        limited: True if a joint or rate limit changed the solution.
    """

    q: Vec
    position_error_m: float
    rotation_error_rad: float
    limited: bool


class ToolFK:
    """Tool-frame forward kinematics of one arm (the MTM handle, the PSM tool tip)."""

    def __init__(self, desc: ArmDescription):
        self.model = build_model(desc)
        self.data = self.model.createData()
        _, self.tool_id = frame_ids(self.model, desc.n_joints)

    def forward(self, q: Vec) -> tuple[Vec, Mat3]:
        """Tool (position (3,) [m], rotation (3, 3)) in the arm base frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        T = self.data.oMf[self.tool_id]
        return T.translation.copy(), T.rotation.copy()


# The orientation task, second to the position: at most this much of its error is taken
# per Newton step [rad], and its least squares are damped by this [rad²]. An unreachable
# orientation (a wrist at its stop, a target past π) otherwise drove large null-space
# swings that bent the tip path and chattered at the rate limits; at 1 kHz a followed
# target moves a few mrad per tick, far below the cap.
ORIENTATION_STEP_RAD = 0.05
ORIENTATION_DAMPING = 1e-3
# The PSM's positioning joints (outer yaw, outer pitch, insertion); the wrist follows them.
_POSITIONING = np.array([True, True, True, False, False, False])
_NONE = np.zeros(6, dtype=bool)
_POSITIONING.flags.writeable = _NONE.flags.writeable = False


class PsmIK:
    """Tool-tip IK for one arm description (PSM: 6 joints for a 6-D pose).

    Args:
        desc: Arm description (the same the simulator uses).
        max_joint_speed: Joint rate limit (n,) in [rad/s] / [m/s].
    """

    def __init__(self, desc: ArmDescription, max_joint_speed: Vec | None = None):
        self.desc = desc
        self.model = build_model(desc)
        self.data = self.model.createData()
        _, self.tool_id = frame_ids(self.model, desc.n_joints)
        n = desc.n_joints
        self.max_speed = (
            np.full(n, 2.0) if max_joint_speed is None else np.asarray(max_joint_speed, float)
        )
        self.qmin, self.qmax = desc.qmin, desc.qmax
        self._I3 = np.eye(3)
        self._damped_o = ORIENTATION_DAMPING * self._I3
        self._I3.flags.writeable = self._damped_o.flags.writeable = False

    def forward(self, q: Vec) -> tuple[Vec, Mat3]:
        """Tool-tip (position (3,) [m], rotation (3, 3)) in the arm base frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        T = self.data.oMf[self.tool_id]
        return T.translation.copy(), T.rotation.copy()

    def solve(
        self,
        q_current: Vec,
        p_target_m: Vec,
        R_target: Mat3,
        dt_s: float,
        iterations: int = 4,
        damping: float = 1e-6,
        tolerance_m: float = 1e-7,
        tolerance_rad: float = 1e-6,
    ) -> IKResult:
        """Joints reaching (``p_target_m``, ``R_target``) from ``q_current`` within one tick
        of ``dt_s`` [s]; ``damping`` [m²] regularises the position's least squares (the
        orientation's is :data:`ORIENTATION_DAMPING`)."""
        q = np.array(q_current, dtype=np.float64)
        qmin, qmax = self.qmin, self.qmax
        free = np.ones(q.shape[0], dtype=bool)  # joints not frozen at a limit
        converged = None  # (p, log3) at q once the errors are within tolerance
        model, data, tool = self.model, self.data, self.tool_id
        for _ in range(iterations):
            # One kinematics pass gives both: in LOCAL_WORLD_ALIGNED the Jacobian call also
            # places the tool frame in data.oMf (tests/slave/test_ik.py checks it; WORLD and
            # LOCAL do not). p and R are views into data, valid until the next call.
            J = pin.computeFrameJacobian(model, data, q, tool, LWA)
            T = data.oMf[tool]
            p, R = T.translation, T.rotation
            log = pin.log3(R.T @ R_target)
            e_p, e_o = p_target_m - p, R @ log  # (3,), (3,) world
            if _norm(e_p) < tolerance_m and _norm(e_o) < tolerance_rad:
                converged = p.copy(), log
                break
            # A positioning joint at its stop: the tip target is out of reach. The wrist
            # (a lever of millimetres) must then not chase it: swung to its own stops, it
            # flipped the jaws by up to 2.4 rad for a few mm of tip position. Withdrawn to
            # its stop, the tip is at the remote centre, where yaw and pitch have no lever
            # either: nothing chases the position then, and the wrist keeps the orientation.
            if free[:3].all():
                position_free = free
            elif not free[2] and q[2] <= qmin[2]:
                position_free = _NONE
            else:
                position_free = free & _POSITIONING
            q_next = q + self._step(J, e_p, e_o, free, position_free, damping)
            beyond = (q_next < qmin) | (q_next > qmax)
            if beyond.any():
                # Frozen at the limit for the rest of this solve: the next steps solve the
                # position with the joints that can still move.
                free &= ~beyond
                q_next = np.minimum(np.maximum(q_next, qmin), qmax)
            q = q_next
        q_lim = q_current + _scaled_to(q - q_current, self.max_speed * dt_s)
        q_lim = np.minimum(np.maximum(q_lim, qmin), qmax)  # (a start beyond them)
        if not math.isfinite(sum(q_lim.tolist())):
            # Only a non-finite target gets here (the node's inputs are validated): hold,
            # rather than a NaN setpoint that every later solve would start from.
            q_hold = np.array(q_current, dtype=np.float64)
            return IKResult(q_hold, math.inf, math.inf, True)
        limited = bool(not free.all() or np.abs(q_lim - q).max() > 1e-12)
        if converged is not None and np.array_equal(q_lim, q):
            p, log = converged  # the pose at q_lim was just computed (half of a 1 kHz solve)
        else:
            p, R = self.forward(q_lim)
            log = pin.log3(R.T @ R_target)
        return IKResult(q_lim, _norm(p - p_target_m), _norm(log), limited)

    def _step(
        self,
        J: Vec,
        e_p: Vec,
        e_o: Vec,
        free: NDArray[np.bool_],
        position_free: NDArray[np.bool_],
        damping: float,
    ) -> Vec:
        """Joint step (n,) for task errors ``e_p`` (3,) [m], ``e_o`` (3,) [rad] with the
        Jacobian ``J`` (6, n): position first (with the ``position_free`` joints), the
        orientation (capped, damped) in its null space, moving only the ``free`` joints."""
        all_free = bool(free.all())
        Jf = J if all_free else J[:, free]
        Jp, Jo = Jf[:3], Jf[3:]
        if not position_free.all():
            Jp = Jp * position_free[free]  # the other joints take no part in the position
        damped = damping * self._I3
        Jp_pinv = Jp.T @ _inv_spd(Jp @ Jp.T + damped)  # (m, 3)
        dq = Jp_pinv @ e_p
        N = np.eye(Jf.shape[1]) - Jp_pinv @ Jp  # motions that leave the position
        JoN = Jo @ N
        r = e_o - Jo @ dq  # what the position step left of the orientation error
        norm_r = _norm(r)
        if norm_r > ORIENTATION_STEP_RAD:
            r = r * (ORIENTATION_STEP_RAD / norm_r)
        dq = dq + N @ (JoN.T @ _solve_spd(JoN @ JoN.T + self._damped_o, r))
        if all_free:
            return dq
        out = np.zeros(J.shape[1])
        out[free] = dq
        return out


def _scaled_to(dq: Vec, step_max: Vec) -> Vec:
    """``dq`` (n,) shortened as a whole (its direction kept) so that no joint moves more
    than ``step_max`` (n,)."""
    ratio = float(np.max(np.abs(dq) / step_max))
    return dq if ratio <= 1.0 else dq / ratio


def _inv_spd(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """A⁻¹ of a symmetric positive-definite ``A`` (3, 3)."""
    return _solve_spd(A, np.eye(A.shape[0]))


def _solve_spd(A: NDArray[np.float64], b: Vec) -> Vec:
    """x with A x = b for a symmetric positive-definite ``A`` (n, n), by Cholesky.

    LAPACK's ``dposv`` called directly: ``np.linalg.solve`` spends ~7 µs of its ~8 µs on
    argument handling at 6×6. ``A`` is J Jᵀ + λ I with λ > 0, so it is positive definite;
    if round-off ever made it fail the test, LU decides.
    """
    _, x, info = dposv(A, b)
    if info != 0:
        return np.asarray(np.linalg.solve(A, b), dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


def _norm(v: Vec) -> float:
    """‖v‖ of a 1-D array, computed as ``np.linalg.norm`` does (√(v·v)), minus its overhead."""
    return math.sqrt(v.dot(v))
