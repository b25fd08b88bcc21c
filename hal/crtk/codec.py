"""Typed, numpy-friendly CDR encoders and decoders for the CRTK topics (SPEC §1).

Every payload is a ROS 2 message serialised by rosbags (:data:`hal.crtk.types.TYPESTORE`)
with the 4-byte encapsulation header ``00 01 00 00`` (CDR, little endian). Decoders also
accept big-endian CDR (``00 00 00 00``), which ROS 2 allows.

Decoders never return garbage: bytes that do not parse raise ``MalformedMessageError``;
parsed values that are inconsistent (array lengths, non-unit quaternion, unknown state)
raise ``InvalidFieldError``; NaN or inf raise ``NonFiniteError``. Encoders check their
inputs the same way. Decoded arrays are read-only.

Time stamps are integers in [ns] (``builtin_interfaces/Time`` is int32 sec + uint32 nanosec).
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.serde import SerdeError

from hal.crtk import types as t
from hal.crtk.errors import InvalidFieldError, MalformedMessageError, NonFiniteError

# CRTK meta-states (collaborative-robotics documentation, "Robot API status").
OPERATING_STATES: Final = ("DISABLED", "ENABLED", "PAUSED", "FAULT")
# |‖q‖ − 1| accepted on the wire (float32-origin quaternions are ~1e-7 off); then renormalised.
QUATERNION_NORM_TOLERANCE: Final = 1e-4
# max |RᵀR − I| and |det R − 1| accepted for a rotation matrix given to encode_pose.
ROTATION_TOLERANCE: Final = 1e-6

_NS_PER_S: Final = 1_000_000_000
_INT32: Final = np.iinfo(np.int32)
_FLOAT32_MAX: Final = float(np.finfo(np.float32).max)

Bytes = bytes | bytearray | memoryview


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


# ---------------------------------------------------------------- encoders


def encode_joint_state(
    stamp_ns: int,
    names: Sequence[str],
    position: ArrayLike = (),
    velocity: ArrayLike = (),
    effort: ArrayLike = (),
    *,
    frame_id: str = "",
) -> bytes:
    """Encode a ``sensor_msgs/JointState``; each array is empty or of ``len(names)``.

    ``names`` may be empty (CRTK clients send ``servo_jp`` without names); the non-empty
    arrays must then agree with each other.
    """
    names_t = _strings(names, "names")
    arrays = [_vec(position, "position"), _vec(velocity, "velocity"), _vec(effort, "effort")]
    _check_joint_lengths(len(names_t), arrays)
    msg = t.JointState(_header(stamp_ns, frame_id), list(names_t), *arrays)
    return _serialize(msg, t.JOINT_STATE)


def encode_pose(
    stamp_ns: int,
    position: ArrayLike,
    rotation: ArrayLike | None = None,
    *,
    quaternion_xyzw: ArrayLike | None = None,
    frame_id: str = "",
) -> bytes:
    """Encode a ``geometry_msgs/PoseStamped`` from position (3,) [m] and an orientation.

    Give exactly one of ``rotation`` (3, 3), orthonormal with det +1, or ``quaternion_xyzw``
    (4,) of unit norm; the wire always carries a normalised quaternion.
    """
    p = _vec(position, "position", 3)
    if rotation is not None and quaternion_xyzw is None:
        q = rotation_to_quaternion(rotation)
    elif quaternion_xyzw is not None and rotation is None:
        q = _unit_quaternion(_vec(quaternion_xyzw, "quaternion_xyzw", 4))
    else:
        raise InvalidFieldError("encode_pose: give exactly one of rotation or quaternion_xyzw")
    pose = t.Pose(t.Point(*p.tolist()), t.Quaternion(*q.tolist()))
    return _serialize(t.PoseStamped(_header(stamp_ns, frame_id), pose), t.POSE_STAMPED)


def encode_twist(
    stamp_ns: int, linear: ArrayLike, angular: ArrayLike, *, frame_id: str = ""
) -> bytes:
    """Encode a ``geometry_msgs/TwistStamped``: linear (3,) [m/s], angular (3,) [rad/s]."""
    twist = t.Twist(_vector3(linear, "linear"), _vector3(angular, "angular"))
    return _serialize(t.TwistStamped(_header(stamp_ns, frame_id), twist), t.TWIST_STAMPED)


def encode_wrench(
    stamp_ns: int, force: ArrayLike, torque: ArrayLike, *, frame_id: str = ""
) -> bytes:
    """Encode a ``geometry_msgs/WrenchStamped``: force (3,) [N], torque (3,) [N·m]."""
    wrench = t.Wrench(_vector3(force, "force"), _vector3(torque, "torque"))
    return _serialize(t.WrenchStamped(_header(stamp_ns, frame_id), wrench), t.WRENCH_STAMPED)


def encode_joy(
    stamp_ns: int, buttons: ArrayLike, axes: ArrayLike = (), *, frame_id: str = ""
) -> bytes:
    """Encode a ``sensor_msgs/Joy``: buttons (m,) int32, axes (k,) float32."""
    axes64 = _vec(axes, "axes")
    if np.any(np.abs(axes64) > _FLOAT32_MAX):
        raise NonFiniteError(f"axes: {axes64.tolist()} overflow float32 (max {_FLOAT32_MAX:g})")
    btn = _int32_vec(buttons, "buttons")
    msg = t.Joy(_header(stamp_ns, frame_id), axes64.astype(np.float32), btn)
    return _serialize(msg, t.JOY)


def encode_operating_state(
    stamp_ns: int, state: str, is_homed: bool, is_busy: bool, *, frame_id: str = ""
) -> bytes:
    """Encode a ``crtk_msgs/OperatingState``; ``state`` is one of :data:`OPERATING_STATES`."""
    _check_state(state)
    msg = t.OperatingState(_header(stamp_ns, frame_id), state, bool(is_homed), bool(is_busy))
    return _serialize(msg, t.OPERATING_STATE)


# ---------------------------------------------------------------- decoders


def decode_joint_state(data: Bytes) -> JointStateData:
    """Decode a ``sensor_msgs/JointState`` (length rules as in :func:`encode_joint_state`)."""
    msg = _deserialize(data, t.JOINT_STATE)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    names = tuple(msg.name)
    position = _vec(msg.position, "position")
    velocity = _vec(msg.velocity, "velocity")
    effort = _vec(msg.effort, "effort")
    _check_joint_lengths(len(names), [position, velocity, effort])
    return JointStateData(stamp_ns, names, position, velocity, effort, frame_id)


def decode_pose(data: Bytes) -> PoseData:
    """Decode a ``geometry_msgs/PoseStamped``; the quaternion must be unit (renormalised)."""
    msg = _deserialize(data, t.POSE_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    p, o = msg.pose.position, msg.pose.orientation
    q = _unit_quaternion(_vec((o.x, o.y, o.z, o.w), "orientation", 4))
    return PoseData(stamp_ns, _vec((p.x, p.y, p.z), "position", 3), q, frame_id)


def decode_twist(data: Bytes) -> TwistData:
    """Decode a ``geometry_msgs/TwistStamped``."""
    msg = _deserialize(data, t.TWIST_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    tw = msg.twist
    return TwistData(stamp_ns, _from3(tw.linear, "linear"), _from3(tw.angular, "angular"), frame_id)


def decode_wrench(data: Bytes) -> WrenchData:
    """Decode a ``geometry_msgs/WrenchStamped``."""
    msg = _deserialize(data, t.WRENCH_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    w = msg.wrench
    return WrenchData(stamp_ns, _from3(w.force, "force"), _from3(w.torque, "torque"), frame_id)


def decode_joy(data: Bytes) -> JoyData:
    """Decode a ``sensor_msgs/Joy``."""
    msg = _deserialize(data, t.JOY)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    buttons = _readonly(np.array(msg.buttons, dtype=np.int32))
    return JoyData(stamp_ns, buttons, _vec(msg.axes, "axes"), frame_id)


def pedal_pressed(joy: JoyData | None) -> bool:
    """A dVRK pedal is pressed while buttons[0] is 1 (2 is a quick tap: press + release)."""
    return joy is not None and len(joy.buttons) > 0 and int(joy.buttons[0]) == 1


def decode_operating_state(data: Bytes) -> OperatingStateData:
    """Decode a ``crtk_msgs/OperatingState``."""
    msg = _deserialize(data, t.OPERATING_STATE)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    _check_state(msg.state)
    return OperatingStateData(stamp_ns, msg.state, bool(msg.is_homed), bool(msg.is_busy), frame_id)


# ---------------------------------------------------------------- rotations


def quaternion_to_rotation(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a unit quaternion (4,) ``[x, y, z, w]``."""
    x, y, z, w = _unit_quaternion(_vec(q_xyzw, "quaternion_xyzw", 4)).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(rotation: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (4,) ``[x, y, z, w]`` with w ≥ 0 of a rotation matrix (3, 3)."""
    R = _finite(rotation, "rotation")
    if R.shape != (3, 3):
        raise InvalidFieldError(f"rotation: expected shape (3, 3), got {R.shape}")
    err = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(float(np.linalg.det(R)) - 1.0))
    if err > ROTATION_TOLERANCE:
        raise InvalidFieldError(
            f"rotation: not a rotation matrix (orthonormality/det error {err:.2e} > "
            f"{ROTATION_TOLERANCE:g})"
        )
    # Shepperd: take the largest of (trace, diagonal) to keep the square root well away from 0.
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    i = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    qa = np.array(q)
    qa = -qa if qa[3] < 0 else qa
    return _readonly(qa / np.linalg.norm(qa))


def _unit_quaternion(q: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidFieldError(
            f"quaternion {q.tolist()} has norm {norm:.6g}; valid: 1 ± {QUATERNION_NORM_TOLERANCE:g}"
        )
    return _readonly(q / norm)


# ---------------------------------------------------------------- helpers


def _serialize(message: object, typename: str) -> bytes:
    return bytes(t.TYPESTORE.serialize_cdr(message, typename, little_endian=True))


def _deserialize(data: Bytes, typename: str) -> Any:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MalformedMessageError(f"{typename}: expected bytes, got {type(data).__name__}")
    # Immutable copy: decoded arrays may be views into it and must not alias a caller's buffer.
    raw = data if isinstance(data, bytes) else bytes(data)
    try:
        return t.TYPESTORE.deserialize_cdr(raw, typename)
    except SerdeError as exc:
        raise MalformedMessageError(f"{typename}: {exc} ({len(raw)} bytes)") from exc
    except (IndexError, TypeError, ValueError, OverflowError) as exc:
        # rosbags' generated code may trip on other garbage; never let it escape untyped.
        raise MalformedMessageError(f"{typename}: undecodable ({len(raw)} bytes): {exc}") from exc


def _header(stamp_ns: int, frame_id: str) -> Any:
    try:
        ns = operator.index(stamp_ns)
    except TypeError as exc:
        raise InvalidFieldError(f"stamp_ns: expected an integer [ns], got {stamp_ns!r}") from exc
    sec, nanosec = divmod(ns, _NS_PER_S)
    if not _INT32.min <= sec <= _INT32.max:
        raise InvalidFieldError(f"stamp_ns = {ns}: seconds {sec} outside int32")
    return t.Header(t.Time(sec, nanosec), _strings((frame_id,), "frame_id")[0])


def _stamp_frame(header: Any) -> tuple[int, str]:
    sec, nanosec = int(header.stamp.sec), int(header.stamp.nanosec)
    if nanosec >= _NS_PER_S:
        raise InvalidFieldError(f"header.stamp.nanosec = {nanosec}; valid: [0, 999999999]")
    return sec * _NS_PER_S + nanosec, header.frame_id


def _strings(values: Sequence[str], name: str) -> tuple[str, ...]:
    if isinstance(values, str):
        raise InvalidFieldError(
            f"{name}: expected a sequence of strings, got the string {values!r}"
        )
    out = tuple(values)
    if len(out) > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(f"{name}: {len(out)} entries; valid: ≤ {t.MAX_SEQUENCE_LENGTH}")
    for s in out:
        if not isinstance(s, str) or "\x00" in s:
            raise InvalidFieldError(f"{name}: {s!r} is not a string without NUL characters")
    return out


def _finite(value: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        # Always a copy: the result is made read-only and must never be the caller's array.
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidFieldError(f"{name}: expected numbers, got {value!r}") from exc
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name}: {arr.tolist()} contains NaN or inf; all must be finite")
    return arr


def _vec(value: ArrayLike, name: str, length: int | None = None) -> NDArray[np.float64]:
    arr = _finite(value, name)
    if arr.ndim != 1 or (length is not None and arr.shape[0] != length):
        want = f"({length},)" if length is not None else "(n,)"
        raise InvalidFieldError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.shape[0] > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(f"{name}: {arr.shape[0]} entries; valid: ≤ {t.MAX_SEQUENCE_LENGTH}")
    return _readonly(arr)


def _int32_vec(value: ArrayLike, name: str) -> NDArray[np.int32]:
    try:
        arr = np.array(value)
    except (TypeError, ValueError) as exc:
        raise InvalidFieldError(f"{name}: expected integers, got {value!r}") from exc
    if arr.size == 0:
        return np.zeros(0, dtype=np.int32)
    if arr.ndim != 1 or arr.dtype.kind not in "biu" or arr.shape[0] > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(
            f"{name}: {value!r}; valid: a 1-D sequence of ≤ {t.MAX_SEQUENCE_LENGTH} integers"
        )
    if arr.min() < _INT32.min or arr.max() > _INT32.max:
        raise InvalidFieldError(f"{name}: {arr.tolist()}; valid: int32 values")
    return arr.astype(np.int32)


def _vector3(value: ArrayLike, name: str) -> Any:
    return t.Vector3(*_vec(value, name, 3).tolist())


def _from3(v: Any, name: str) -> NDArray[np.float64]:
    return _vec((v.x, v.y, v.z), name, 3)


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    """Freeze an array this module owns (never one a caller passed in)."""
    arr.flags.writeable = False
    return arr


def _check_joint_lengths(n_names: int, arrays: list[NDArray[np.float64]]) -> None:
    lengths = {len(a) for a in arrays if len(a)} | ({n_names} if n_names else set())
    if len(lengths) > 1:
        got = ", ".join(
            f"{n}={len(a)}" for n, a in zip(("position", "velocity", "effort"), arrays, strict=True)
        )
        raise InvalidFieldError(
            f"JointState: names={n_names}, {got}; each non-empty array must have one length "
            "(that of names when names are given)"
        )


def _check_state(state: object) -> None:
    if state not in OPERATING_STATES:
        raise InvalidFieldError(
            f"OperatingState.state = {state!r}; valid: {', '.join(OPERATING_STATES)}"
        )
