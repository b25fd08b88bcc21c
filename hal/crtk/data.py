"""The typed values the CRTK decoders return (:mod:`hal.crtk.codec`): frozen, with
read-only arrays, so one decoded value may be shared between threads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hal.crtk.rotations import quaternion_to_rotation


@dataclass(frozen=True)
class JointStateData:
    """``sensor_msgs/JointState``; each array is empty or of ``len(names)`` (if any names)."""

    stamp_ns: int
    names: tuple[str, ...]
    position: NDArray[np.float64]  # (n,) [rad] or [m], or (0,)
    velocity: NDArray[np.float64]  # (n,) [rad/s] or [m/s], or (0,)
    effort: NDArray[np.float64]  # (n,) [N·m] or [N], or (0,)
    frame_id: str = ""


@dataclass(frozen=True)
class PoseData:
    """``geometry_msgs/PoseStamped``: a pose expressed in ``frame_id``."""

    stamp_ns: int
    position: NDArray[np.float64]  # (3,) [m]
    quaternion_xyzw: NDArray[np.float64]  # (4,) unit norm
    frame_id: str = ""

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Rotation matrix (3, 3) of :attr:`quaternion_xyzw`."""
        return quaternion_to_rotation(self.quaternion_xyzw)


@dataclass(frozen=True)
class TwistData:
    """``geometry_msgs/TwistStamped``."""

    stamp_ns: int
    linear: NDArray[np.float64]  # (3,) [m/s]
    angular: NDArray[np.float64]  # (3,) [rad/s]
    frame_id: str = ""


@dataclass(frozen=True)
class WrenchData:
    """``geometry_msgs/WrenchStamped``."""

    stamp_ns: int
    force: NDArray[np.float64]  # (3,) [N]
    torque: NDArray[np.float64]  # (3,) [N·m]
    frame_id: str = ""


@dataclass(frozen=True)
class JoyData:
    """``sensor_msgs/Joy``; CRTK pedals use ``buttons[0]`` (0 released, 1 pressed, 2 tap)."""

    stamp_ns: int
    buttons: NDArray[np.int32]  # (m,)
    axes: NDArray[np.float64]  # (k,), float32 on the wire (exact in float64)
    frame_id: str = ""


@dataclass(frozen=True)
class OperatingStateData:
    """``crtk_msgs/OperatingState``; ``state`` is one of :data:`OPERATING_STATES`."""

    stamp_ns: int
    state: str
    is_homed: bool
    is_busy: bool
    frame_id: str = ""


def pedal_pressed(joy: JoyData | None) -> bool:
    """A dVRK pedal is pressed while buttons[0] is 1 (2 is a quick tap: press + release)."""
    return joy is not None and len(joy.buttons) > 0 and int(joy.buttons[0]) == 1
