"""In-process devices on a `SimWorld`: the `hal.interfaces` protocols (Arm, ForceSensor,
FootPedals) served by the simulator.

Commands are checked before anything is applied. Rejected — raising a `CommandError` and
counted in the device's `rejected` — are: a vector of the wrong size, non-finite values,
unknown or missing joint names, and values far outside the limits (servo_jp: beyond a
joint limit by more than `POSITION_TOLERANCE` of the joint's range; servo_jf: beyond
`EFFORT_REJECT_FACTOR` · ftmax, a unit or sign-convention error rather than saturation).
Values just beyond the limits are clamped, as the dVRK does, and `Sent.clamped` says so.
Commands to a device that is not connected raise `DeviceStateError` and are counted too.

Lifecycle: `connect()` enables the arm, which then holds its present position (servo_jp on
itself) like an enabled dVRK arm; `close()` disables it (motors off: zero effort).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hal.interfaces import CartesianPose, JointMeasurement, OperatingState, PedalState, Sent
from hal.lifecycle import Lifecycle
from hal.mujoco.errors import (
    CommandError,
    CommandRangeError,
    CommandShapeError,
    DeviceStateError,
    NonFiniteCommandError,
    UnknownJointError,
)
from hal.mujoco.sensor import TrocarSensorModel
from hal.mujoco.surgeon import ScriptedSurgeon
from hal.mujoco.world import SimWorld

Vec = NDArray[np.float64]
POSITION_TOLERANCE = 0.1  # fraction of a joint's range clamped rather than rejected
EFFORT_REJECT_FACTOR = 10.0  # |effort| above this many ftmax is rejected, not clamped


class _Device(Lifecycle):
    """connect / close / context manager, and the rejected-command counter."""

    name: str

    def __init__(self) -> None:
        self.connected = False
        self.rejected = 0  # commands refused (never applied)

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _require_connected(self) -> None:
        if not self.connected:
            raise DeviceStateError(f"{self.name}: not connected; call connect() first")


class SimArm(_Device):
    """An MTM or PSM of the world, by its CRTK name (scenario mtm.name / psm.name)."""

    def __init__(self, world: SimWorld, name: str) -> None:
        super().__init__()
        if name not in world.arms:
            raise ValueError(f"no arm '{name}' in the world; arms: {sorted(world.arms)}")
        self.name = name
        self._world = world
        self._plant = world.arms[name]
        self.joint_names: tuple[str, ...] = self._plant.desc.joint_names
        # The dVRK console's names for the same joints (PSM: outer_yaw, ...), taken as
        # these in the same order, as the real arm would take them.
        self.console_joint_names = self._plant.desc.console_joint_names
        p = self._plant
        span = p.qmax - p.qmin
        self._q_reject_lo = p.qmin - POSITION_TOLERANCE * span
        self._q_reject_hi = p.qmax + POSITION_TOLERANCE * span
        limit = EFFORT_REJECT_FACTOR * p.ftmax
        self._tau_reject_lo, self._tau_reject_hi = -limit, limit
        # The same bounds as plain floats, for the per-command range test (see _validate).
        self._bounds = {
            "servo_jp": (self._q_reject_lo.tolist(), self._q_reject_hi.tolist()),
            "servo_jf": (self._tau_reject_lo.tolist(), self._tau_reject_hi.tolist()),
        }

    def connect(self) -> None:
        if not self.connected:
            p = self._plant
            p.command_position(p.qpos.copy(), self._world.time_s)
        super().connect()

    def close(self) -> None:
        if self.connected:
            self._plant.command_effort(np.zeros(self._plant.n))
        super().close()

    def operating_state(self) -> OperatingState:
        if not self.connected:
            return OperatingState.DISABLED
        return OperatingState.FAULT if self._world.fault else OperatingState.ENABLED

    # --- measurements --------------------------------------------------------------------

    def measured_js(self) -> JointMeasurement:
        self._require_connected()
        p = self._plant
        return JointMeasurement(
            self._world.time_s, p.qpos.copy(), p.qvel.copy(), p.applied_effort.copy()
        )

    def measured_cp(self) -> CartesianPose:
        self._require_connected()
        T = self._plant.tool_pose_in_base()
        return CartesianPose(self._world.time_s, T[:3, 3].copy(), T[:3, :3].copy())

    def measured_cv(self) -> tuple[float, Vec, Vec]:
        """(t_s, linear (3,) [m/s], angular (3,) [rad/s]): tool-frame twist, base frame."""
        self._require_connected()
        twist = self._plant.tool_velocity_in_base(self._world.model, self._world.data)
        return self._world.time_s, twist[:3], twist[3:]

    # --- commands ------------------------------------------------------------------------

    def servo_jp(self, position: ArrayLike, names: Sequence[str] | None = None) -> Sent:
        """Joint position setpoint (n,) [rad | m], in `joint_names` order unless `names`
        gives the order; tracked by the arm's PID."""
        p = self._plant
        q = self._checked(position, names, "servo_jp", self._q_reject_lo, self._q_reject_hi)
        sent = np.minimum(np.maximum(q, p.qmin), p.qmax)  # np.clip, minus its overhead
        p.command_position(sent, self._world.time_s)
        return Sent(sent, sent.tolist() != q.tolist())  # clamped (lists: 1 kHz, no ufunc)

    def servo_jf(self, effort: ArrayLike, names: Sequence[str] | None = None) -> Sent:
        """Joint effort (n,) [N m | N], in `joint_names` order unless `names` gives the
        order; clamped to ±ftmax."""
        p = self._plant
        tau = self._checked(effort, names, "servo_jf", self._tau_reject_lo, self._tau_reject_hi)
        sent = np.minimum(np.maximum(tau, -p.ftmax), p.ftmax)  # np.clip, minus its overhead
        p.command_effort(sent)
        return Sent(sent, sent.tolist() != tau.tolist())

    def hold(self) -> None:
        """CRTK ``hold``: the joints stay at the current position setpoint (where they are,
        if the arm was effort-controlled); the next servo_jp stream starts from rest, so
        a stream resuming after a hold is not read as a velocity step."""
        self._require_connected()
        self._plant.hold(self._world.time_s)

    def _checked(
        self, value: ArrayLike, names: Sequence[str] | None, command: str, lo: Vec, hi: Vec
    ) -> Vec:
        try:
            return self._validate(value, names, command, lo, hi)
        except (CommandError, DeviceStateError):
            self.rejected += 1
            raise

    def _validate(
        self, value: ArrayLike, names: Sequence[str] | None, command: str, lo: Vec, hi: Vec
    ) -> Vec:
        """``value`` as a float64 vector in joint order, if valid (the caller's array is
        only read, never kept: the commands apply clamped copies)."""
        self._require_connected()
        n = self._plant.n
        try:
            v = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise CommandShapeError(f"{self.name}.{command}: not a numeric vector ({err})") from err
        if v.shape != (n,):
            raise CommandShapeError(
                f"{self.name}.{command}: needs shape ({n},) for joints {list(self.joint_names)}; "
                f"got shape {v.shape}"
            )
        if names is not None:
            given = tuple(names)
            if given == self.console_joint_names:
                given = self.joint_names  # the console's names, in the console's order
            if given != self.joint_names:  # in order: as it is
                v = self._reorder(v, given, f"{self.name}.{command}")
        # Fast test first (plain floats; this runs for every command at 1 kHz): within the
        # finite bounds also means finite, since NaN fails every comparison.
        for x, low, high in zip(v.tolist(), *self._bounds[command], strict=True):
            if not low <= x <= high:
                break
        else:
            return v
        where = f"{self.name}.{command}"
        if not np.all(np.isfinite(v)):
            raise NonFiniteCommandError(f"{where}: values must be finite; got {v.tolist()}")
        k = int(np.flatnonzero((v < lo) | (v > hi))[0])
        raise CommandRangeError(
            f"{where}: {self.joint_names[k]} = {v[k]} is out of range; valid "
            f"[{lo[k]:.6g}, {hi[k]:.6g}] (values beyond the limits are clamped up to there)"
        )

    def _reorder(self, v: Vec, names: Sequence[str], where: str) -> Vec:
        names = list(names)
        unknown = [x for x in names if x not in self.joint_names]
        if unknown or len(names) != len(v) or sorted(names) != sorted(self.joint_names):
            raise UnknownJointError(
                f"{where}: joint names must be exactly {list(self.joint_names)} (any order); "
                f"got {names}" + (f", unknown {unknown}" if unknown else "")
            )
        out = np.empty_like(v)
        for value, x in zip(v, names, strict=True):
            out[self.joint_names.index(x)] = value
        return out


class SimForceSensor(_Device):
    """The trocar sensor: measured_cf() → (t_s, force (3,) [N], PSM base frame)."""

    def __init__(self, sensor: TrocarSensorModel, name: str = "trocar") -> None:
        super().__init__()
        self.name = name
        self._sensor = sensor

    def measured_cf(self) -> tuple[float, Vec]:
        self._require_connected()
        return self._sensor.t_s, self._sensor.reading_n.copy()


class SimFootPedals(_Device):
    """Coag and clutch pedals and the operator-presence sensor, driven by the surgeon."""

    def __init__(self, surgeon: ScriptedSurgeon, name: str = "footpedals") -> None:
        super().__init__()
        self.name = name
        self._surgeon = surgeon

    def coag(self) -> PedalState:
        self._require_connected()
        return self._surgeon.coag

    def clutch(self) -> PedalState:
        self._require_connected()
        return self._surgeon.clutch

    def operator_present(self) -> bool:
        self._require_connected()
        return self._surgeon.operator_present
