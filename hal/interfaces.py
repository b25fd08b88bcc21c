"""Device roles the services talk to, whatever backend serves them (SPEC §1).

Each role is a small Protocol in CRTK vocabulary. Backends implement them: the MuJoCo
simulator in process (``hal.mujoco``), and CRTK topics over Zenoh (served by the simulator
or by a real dVRK through zenoh-bridge-ros2dds / rmw_zenoh). Commands return what was
actually sent after clamping to the device limits, so a caller can account for it.
"""

from __future__ import annotations

from enum import StrEnum
from types import TracebackType
from typing import NamedTuple, Protocol, Self

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]


class OperatingState(StrEnum):
    """CRTK operating states."""

    DISABLED = "DISABLED"
    ENABLED = "ENABLED"
    PAUSED = "PAUSED"
    FAULT = "FAULT"


class PedalState(StrEnum):
    """dVRK foot-pedal events (sensor_msgs/Joy buttons[0]: 0, 1, 2)."""

    RELEASED = "released"
    PRESSED = "pressed"
    TAP = "tap"


# buttons[0] of the dVRK's sensor_msgs/Joy pedal messages, per state (SPEC §1).
PEDAL_BUTTON: dict[PedalState, int] = {
    PedalState.RELEASED: 0,
    PedalState.PRESSED: 1,
    PedalState.TAP: 2,
}


class JointMeasurement(NamedTuple):
    """measured_js: joint position (n,) [rad | m], velocity (n,), effort (n,) [N m | N]."""

    t_s: float
    position: Vec
    velocity: Vec
    effort: Vec


class CartesianPose(NamedTuple):
    """measured_cp: position (3,) [m] and rotation (3, 3) in the arm's base frame."""

    t_s: float
    position_m: Vec
    rotation: NDArray[np.float64]


class Sent(NamedTuple):
    """What a command actually sent: the clamped vector, in the device's ``joint_names``
    order (whatever order the command named), and whether clamping happened."""

    value: Vec
    clamped: bool


class Device(Protocol):
    """Lifecycle shared by every device: connect, close, and use as a context manager."""

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class Arm(Device, Protocol):
    """An MTM or a PSM."""

    name: str

    def measured_js(self) -> JointMeasurement: ...

    def measured_cp(self) -> CartesianPose: ...

    def servo_jp(self, position: Vec) -> Sent: ...

    def servo_jf(self, effort: Vec) -> Sent: ...

    def hold(self) -> None:
        """CRTK ``hold``: keep the joints at the current setpoint (where they are, if
        effort-controlled), and start the next servo_jp stream from rest."""
        ...

    def operating_state(self) -> OperatingState: ...


class ForceSensor(Device, Protocol):
    """The trocar force sensor: the tissue's force on the tool (3,) in [N], slave frame."""

    def measured_cf(self) -> tuple[float, Vec]: ...


class FootPedals(Device, Protocol):
    """Coag and clutch pedals and the operator-presence sensor."""

    def coag(self) -> PedalState: ...

    def clutch(self) -> PedalState: ...

    def operator_present(self) -> bool: ...


class Clock(Protocol):
    """Time as the loops see it: simulated (lockstep) or the wall clock (real time)."""

    def now_s(self) -> float: ...
