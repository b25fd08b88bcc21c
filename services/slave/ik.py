"""PSM inverse kinematics: tool-tip pose → joint positions, with joint and rate limits.

Damped least squares on pinocchio's frame Jacobian, warm-started from the current joints
(at 1 kHz the target moves little, so one to three iterations converge). The result is
clamped to the joint limits and to a maximum joint step per tick, so a jump of the
target never becomes a jump of the arm.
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


class PsmIK:
    """Tool-tip IK for one arm description (PSM: 6 joints for a 6-D pose).

    Args:
        desc: Arm description (the same the simulator uses).
        max_joint_speed: Joint rate limit (n,) in [rad/s] / [m/s].
        orientation_weight: Weight in [m/rad] of orientation error against position error.
    """

    def __init__(
        self,
        desc: ArmDescription,
        max_joint_speed: Vec | None = None,
        orientation_weight: float = 0.05,
    ):
        self.desc = desc
        self.model = build_model(desc)
        self.data = self.model.createData()
        _, self.tool_id = frame_ids(self.model, desc.n_joints)
        n = desc.n_joints
        self.max_speed = (
            np.full(n, 2.0) if max_joint_speed is None else np.asarray(max_joint_speed, float)
        )
        self.w_rot = orientation_weight
        self.qmin, self.qmax = desc.qmin, desc.qmax
        w = orientation_weight
        self._W = np.diag([1.0, 1.0, 1.0, w, w, w])  # task weights, fixed: built once
        self._I6 = np.eye(6)
        self._W.flags.writeable = self._I6.flags.writeable = False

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
        """Joints reaching (``p_target_m``, ``R_target``) from ``q_current`` within one tick."""
        q = np.array(q_current, dtype=np.float64)
        W = self._W
        damped = damping * self._I6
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
            e = np.concatenate([p_target_m - p, R @ log])  # (6,) world
            if _norm(e[:3]) < tolerance_m and _norm(e[3:]) < tolerance_rad:
                converged = p.copy(), log
                break
            J = W @ J
            dq = J.T @ _solve_spd(J @ J.T + damped, W @ e)
            q = q + dq
        step = self.max_speed * dt_s
        # np.clip twice, as minimum/maximum (the same values, without np.clip's overhead)
        q_lim = np.minimum(np.maximum(q, q_current - step), q_current + step)
        q_lim = np.minimum(np.maximum(q_lim, self.qmin), self.qmax)
        if not math.isfinite(sum(q_lim.tolist())):
            # Only a non-finite target gets here (the node's inputs are validated): hold,
            # rather than a NaN setpoint that every later solve would start from.
            q_hold = np.array(q_current, dtype=np.float64)
            return IKResult(q_hold, math.inf, math.inf, True)
        limited = bool((np.abs(q_lim - q) > 1e-12).any())
        if converged is not None and np.array_equal(q_lim, q):
            p, log = converged  # the pose at q_lim was just computed (half of a 1 kHz solve)
        else:
            p, R = self.forward(q_lim)
            log = pin.log3(R.T @ R_target)
        return IKResult(q_lim, _norm(p - p_target_m), _norm(log), limited)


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
