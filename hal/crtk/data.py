"""The typed values the CRTK decoders return (:mod:`hal.crtk.codec`): immutable, with
read-only arrays, so one decoded value may be shared between threads.

Named tuples rather than frozen dataclasses, as every record built at each 1 kHz tick in
this project: a frozen dataclass sets each field through ``object.__setattr__``, ~1 µs
more per record, and the in-process system builds about twenty per tick."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hal.crtk.rotations import quaternion_to_rotation


class JointStateData(NamedTuple):
    """``sensor_msgs/JointState``; each array is empty or of ``len(names)`` (if any names)."""

    stamp_ns: int
    names: tuple[str, ...]
    position: NDArray[np.float64]  # (n,) [rad] or [m], or (0,)
    velocity: NDArray[np.float64]  # (n,) [rad/s] or [m/s], or (0,)
    effort: NDArray[np.float64]  # (n,) [N·m] or [N], or (0,)
    frame_id: str = ""


class PoseData(NamedTuple):
    """``geometry_msgs/PoseStamped``: a pose expressed in ``frame_id``."""

    stamp_ns: int
    position: NDArray[np.float64]  # (3,) [m]
    quaternion_xyzw: NDArray[np.float64]  # (4,) unit norm
    frame_id: str = ""

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Rotation matrix (3, 3) of :attr:`quaternion_xyzw`."""
        return quaternion_to_rotation(self.quaternion_xyzw)


class TwistData(NamedTuple):
    """``geometry_msgs/TwistStamped``."""

    stamp_ns: int
    linear: NDArray[np.float64]  # (3,) [m/s]
    angular: NDArray[np.float64]  # (3,) [rad/s]
    frame_id: str = ""


class WrenchData(NamedTuple):
    """``geometry_msgs/WrenchStamped``."""

    stamp_ns: int
    force: NDArray[np.float64]  # (3,) [N]
    torque: NDArray[np.float64]  # (3,) [N·m]
    frame_id: str = ""


class JoyData(NamedTuple):
    """``sensor_msgs/Joy``; CRTK pedals use ``buttons[0]`` (0 released, 1 pressed, 2 tap)."""

    stamp_ns: int
    buttons: NDArray[np.int32]  # (m,)
    axes: NDArray[np.float64]  # (k,), float32 on the wire (exact in float64)
    frame_id: str = ""


class OperatingStateData(NamedTuple):
    """``crtk_msgs/OperatingState``; ``state`` is one of :data:`OPERATING_STATES`."""

    stamp_ns: int
    state: str
    is_homed: bool
    is_busy: bool
    frame_id: str = ""


def pedal_pressed(joy: JoyData | None) -> bool:
    """A dVRK pedal is pressed while buttons[0] is 1 (2 is a quick tap: press + release)."""
    return joy is not None and len(joy.buttons) > 0 and int(joy.buttons[0]) == 1


def pedal_tapped(joy: JoyData | None) -> bool:
    """A dVRK pedal's quick tap (buttons[0] is 2): a press and a release in one event."""
    return joy is not None and len(joy.buttons) > 0 and int(joy.buttons[0]) == 2


def takes_commands(state: OperatingStateData) -> bool:
    """Whether an arm in this CRTK operating state takes servo commands: ENABLED, homed
    and not busy (homing, or moving on its own)."""
    return state.state == "ENABLED" and state.is_homed and not state.is_busy
