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
arm. The arithmetic of an iteration and of the limits is compiled
(:mod:`services.slave.ik_kernel`); the kinematics are pinocchio's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hal.models.description import ArmDescription
from hal.models.pinocchio_model import build_model, frame_ids
from services.compiled import kernel_array
from services.slave import ik_kernel as kernel

Vec = NDArray[np.float64]
Mat3 = NDArray[np.float64]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class IKResult(NamedTuple):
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
        # The tool frame's placement in pinocchio's data, taken once (every kinematics
        # call writes it in place; indexing oMf builds a new reference, ~1 µs).
        self.placement = self.data.oMf[self.tool_id]

    def forward(self, q: Vec) -> tuple[Vec, Mat3]:
        """Tool (position (3,) [m], rotation (3, 3)) in the arm base frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        T = self.placement
        return T.translation.copy(), T.rotation.copy()


# The orientation task, second to the position: at most this much of its error is taken
# per Newton step [rad], and its least squares are damped by this [rad²]. An unreachable
# orientation (a wrist at its stop, a target past π) otherwise drove large null-space
# swings that bent the tip path and chattered at the rate limits; at 1 kHz a followed
# target moves a few mrad per tick, far below the cap.
ORIENTATION_STEP_RAD = 0.05
ORIENTATION_DAMPING = 1e-3


class PsmIK(ToolFK):
    """Tool-tip IK for one arm description (PSM: 6 joints for a 6-D pose); its
    :meth:`forward` is the tool tip's (:class:`ToolFK`).

    Args:
        desc: Arm description (the same the simulator uses).
        max_joint_speed: Joint rate limit (n,) in [rad/s] / [m/s].
    """

    def __init__(self, desc: ArmDescription, max_joint_speed: Vec | None = None):
        super().__init__(desc)
        self.desc = desc
        n = desc.n_joints
        self.max_speed = (
            np.full(n, 2.0) if max_joint_speed is None else np.array(max_joint_speed, float)
        )
        if self.max_speed.shape != (n,) or not np.all(self.max_speed > 0.0):
            raise ValueError(
                f"max_joint_speed must be {n} values > 0 [rad/s | m/s]; got {self.max_speed}"
            )
        self.qmin = np.ascontiguousarray(desc.qmin, dtype=np.float64)
        self.qmax = np.ascontiguousarray(desc.qmax, dtype=np.float64)
        self._all_free = np.ones(n, dtype=np.bool_)
        # Compiled (or loaded from the cache) now, not in the first 1 kHz tick.
        q0 = np.clip(np.zeros(n), self.qmin, self.qmax)
        p, R = self.forward(q0)
        self.solve(q0, p + 1e-3, R, 1e-3)
        # Whichever branch that solve took, every kernel it may call is compiled now, for
        # the array types it passes (pinocchio's views, and kernel_array copies).
        pin.framesForwardKinematics(self.model, self.data, q0)
        T = self.data.oMf[self.tool_id]
        kernel.pose_errors(T.translation, T.rotation, kernel_array(p), kernel_array(R), np.empty(2))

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
        if not (dt_s > 0.0 and damping > 0.0):
            raise ValueError(f"dt_s = {dt_s} s and damping = {damping} m²: both must be > 0")
        q_start = kernel_array(q_current)  # (n,), never written
        q = q_start.copy()  # the iterations work on it in place
        p_target = kernel_array(p_target_m)
        R_target = kernel_array(R_target)
        n = self.qmin.shape[0]
        if q.shape != (n,) or p_target.shape != (3,) or R_target.shape != (3, 3):
            # The kernels index without bounds checks: a wrong shape must stop here.
            raise ValueError(
                f"q_current {q.shape}, p_target_m {p_target.shape}, R_target "
                f"{R_target.shape}: expected ({n},), (3,) and (3, 3)"
            )
        if not math.isfinite(
            sum(q.tolist()) + sum(p_target.tolist()) + sum(R_target.ravel().tolist())
        ):
            # No validated input gets here (the node checks its inputs): hold, rather than
            # a NaN setpoint that every later solve would start from.
            return IKResult(q_start, math.inf, math.inf, True)
        qmin, qmax = self.qmin, self.qmax
        free = self._all_free.copy()  # joints not frozen at a limit
        converged = False  # the errors at q are within tolerance
        errors = np.empty(2)  # (position [m], angle [rad]) at the last pose evaluated
        model, data, tool = self.model, self.data, self.tool_id
        # Floats: an int would be another kernel specialisation, compiled at this call.
        damping, tol_m, tol_rad = float(damping), float(tolerance_m), float(tolerance_rad)
        for _ in range(iterations):
            # One kinematics pass gives both: in LOCAL_WORLD_ALIGNED the Jacobian call also
            # places the tool frame in data.oMf (tests/slave/test_ik.py checks it; WORLD and
            # LOCAL do not). Its translation and rotation are views into data.
            J = pin.computeFrameJacobian(model, data, q, tool, LWA)
            T = self.placement
            converged = kernel.iterate(
                J, T.translation, T.rotation, R_target, p_target, q, free, qmin, qmax,
                damping, tol_m, tol_rad, ORIENTATION_STEP_RAD, ORIENTATION_DAMPING, errors,
            )  # fmt: skip
            if converged:
                break
        q_lim = np.empty_like(q)
        finite, moved = kernel.limit_tick(q_start, q, self.max_speed * dt_s, qmin, qmax, q_lim)
        if not finite:  # finite inputs, overflowed arithmetic: hold as above
            return IKResult(q_start, math.inf, math.inf, True)
        limited = moved > 1e-12 or not all(free.tolist())  # (ndarray.all: ~4 µs in the loop)
        if not (converged and moved == 0.0):  # else: errors are those at q_lim already
            pin.framesForwardKinematics(model, data, q_lim)
            T = self.placement
            kernel.pose_errors(T.translation, T.rotation, p_target, R_target, errors)
        position_error, rotation_error = errors.tolist()
        return IKResult(q_lim, position_error, rotation_error, limited)
