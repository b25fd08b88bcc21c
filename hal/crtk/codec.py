"""Typed, numpy-friendly CDR encoders and decoders for the CRTK topics (SPEC §1).

Every payload is a ROS 2 message in the bytes rosbags (:data:`hal.crtk.types.TYPESTORE`)
serialises, with the 4-byte encapsulation header ``00 01 00 00`` (CDR, little endian):
serialised by rosbags, or, for the types sent every tick (joint states, wrenches, poses,
twists), packed to the same bytes by :mod:`hal.crtk.cdr_pack`. Decoders (rosbags) also
accept big-endian CDR (``00 00 00 00``), which ROS 2 allows.

Decoders never return garbage: bytes that do not parse raise ``MalformedMessageError``;
parsed values that are inconsistent (array lengths, non-unit quaternion, unknown state)
raise ``InvalidFieldError``; NaN or inf raise ``NonFiniteError``. Encoders check their
inputs the same way. Decoded arrays are read-only. In one process, joint states and
wrenches it encoded itself decode from memory (:mod:`hal.crtk.recent`); their arrays are
then views into the payload, little-endian and 4 bytes off 8-byte alignment (CDR aligns
from after the header): numpy reads them as any array, and the cores copy their inputs
(:func:`services.compiled.kernel_array`) before compiled code sees them.

Time stamps are integers in [ns] (``builtin_interfaces/Time`` is int32 sec + uint32 nanosec).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.serde import SerdeError

from hal.crtk import recent
from hal.crtk import types as t
from hal.crtk.cdr_pack import (
    joint_state_layout,
    pack_stamped_doubles,
    pack_wrench_stamped,
    wrench_arrays,
)
from hal.crtk.checks import (
    check_joint_lengths,
    int32_vector,
    readonly,
    received_vectors,
    received_xyz,
    strings,
    vector,
    vectors_to_send,
    xyz,
)

# Re-exported: the decoded values live in hal.crtk.data, rotations in hal.crtk.rotations;
# callers use them from here too.
from hal.crtk.data import JointStateData as JointStateData
from hal.crtk.data import JoyData as JoyData
from hal.crtk.data import OperatingStateData as OperatingStateData
from hal.crtk.data import PoseData as PoseData
from hal.crtk.data import TwistData as TwistData
from hal.crtk.data import WrenchData as WrenchData
from hal.crtk.data import pedal_pressed as pedal_pressed
from hal.crtk.data import pedal_tapped as pedal_tapped
from hal.crtk.errors import InvalidFieldError, MalformedMessageError, NonFiniteError
from hal.crtk.rotations import QUATERNION_NORM_TOLERANCE as QUATERNION_NORM_TOLERANCE
from hal.crtk.rotations import ROTATION_TOLERANCE as ROTATION_TOLERANCE
from hal.crtk.rotations import quaternion_to_rotation as quaternion_to_rotation
from hal.crtk.rotations import rotation_to_quaternion, unit_quaternion
from hal.interfaces import PEDAL_BUTTON

# CRTK meta-states (collaborative-robotics documentation, "Robot API status").
OPERATING_STATES: Final = ("DISABLED", "ENABLED", "PAUSED", "FAULT")

_NS_PER_S: Final = 1_000_000_000
# int32 bounds as plain ints: np.iinfo's properties cost a Python call each, per message.
_INT32_MIN: Final = int(np.iinfo(np.int32).min)
_INT32_MAX: Final = int(np.iinfo(np.int32).max)
_FLOAT32_MAX: Final = float(np.finfo(np.float32).max)

Bytes = bytes | bytearray | memoryview


# Payloads this process encoded, decoded from memory inside recent.sharing() (the 1 kHz
# streams between services in one process; see hal.crtk.recent).
_JOINT_STATES: recent.Recent[JointStateData] = recent.Recent()
_WRENCHES: recent.Recent[WrenchData] = recent.Recent()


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
    payload = _joint_state_fast(stamp_ns, names, position, velocity, effort, frame_id)
    if payload is not None:
        return payload
    names_t = strings(names, "names")
    fast = vectors_to_send((position, velocity, effort))
    if fast is None:  # not plain finite vectors: the full checks say which is wrong
        arrays = [
            vector(position, "position"),
            vector(velocity, "velocity"),
            vector(effort, "effort"),
        ]
        lists = [a.tolist() for a in arrays]
    else:
        arrays, lists = fast
    check_joint_lengths(len(names_t), arrays)
    sec, nanosec = _stamp(stamp_ns)
    frame = strings((frame_id,), "frame_id")[0]
    lengths = (len(lists[0]), len(lists[1]), len(lists[2]))
    layout = joint_state_layout(frame, names_t, lengths)
    if type(names) is tuple:
        if len(_SENT_LAYOUTS) >= _SENT_LAYOUTS_MAX:  # the oldest makes room (a sender
            _SENT_LAYOUTS.pop(next(iter(_SENT_LAYOUTS)), None)  # with a new tuple per call)
        # names: the caller's very tuple, kept alive here, so its id is never reused.
        _SENT_LAYOUTS[id(names)] = (names, frame, lengths, layout)
    return _pack_joint_state(layout, stamp_ns, sec, nanosec, names_t, lists, frame_id)


# Joint-state layouts by the id of the names tuple a sender passes (each sender passes the
# same tuple at every tick): (that tuple, frame_id, array lengths, layout), all checked
# once. The 1 kHz streams then skip re-checking names and hashing them into the layout.
_SENT_LAYOUTS: dict[int, tuple[tuple[str, ...], str, tuple[int, int, int], Any]] = {}
_SENT_LAYOUTS_MAX: Final = 64
_F64: Final = np.dtype(np.float64)


def _joint_state_fast(
    stamp_ns: int,
    names: object,
    position: object,
    velocity: object,
    effort: object,
    frame_id: str,
) -> bytes | None:
    """:func:`encode_joint_state` for what a sender passes at every tick (the names tuple
    of an earlier message, 1-D float64 arrays or empty sequences, finite values), or None:
    then the full checks run. The stamp is checked as the full path checks it."""
    entry = _SENT_LAYOUTS.get(id(names))
    if entry is None or entry[0] is not names or entry[1] != frame_id:
        return None
    lists: list[list[float]] = []
    for a in (position, velocity, effort):
        if type(a) is np.ndarray and a.dtype == _F64 and a.ndim == 1:
            lists.append(a.tolist())
        elif (type(a) is tuple or type(a) is list) and not a:  # an array not sent
            lists.append([])
        else:
            return None
    p, v, e = lists
    if (len(p), len(v), len(e)) != entry[2] or not math.isfinite(sum(p) + sum(v) + sum(e)):
        return None
    sec, nanosec = _stamp(stamp_ns)  # raises as the full path would: the rest is valid
    return _pack_joint_state(entry[3], stamp_ns, sec, nanosec, entry[0], (p, v, e), frame_id)


def _pack_joint_state(
    layout: Any,
    stamp_ns: int,
    sec: int,
    nanosec: int,
    names: tuple[str, ...],
    lists: Sequence[Sequence[float]],
    frame_id: str,
) -> bytes:
    payload: bytes = layout.pack(sec, nanosec, lists)
    if recent.active():
        # Views into the payload: read-only, and the caller may reuse its own arrays.
        p, v, e = layout.arrays(payload)
        value = JointStateData(operator.index(stamp_ns), names, p, v, e, frame_id)
        _JOINT_STATES.remember(payload, value)
    return payload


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
    p = xyz(position, "position")
    if rotation is not None and quaternion_xyzw is None:
        q = rotation_to_quaternion(rotation)
    elif quaternion_xyzw is not None and rotation is None:
        q = unit_quaternion(vector(quaternion_xyzw, "quaternion_xyzw", 4))
    else:
        raise InvalidFieldError("encode_pose: give exactly one of rotation or quaternion_xyzw")
    sec, nanosec = _stamp(stamp_ns)
    frame = strings((frame_id,), "frame_id")[0]
    return pack_stamped_doubles(sec, nanosec, frame, (*p, *q.tolist()))


def encode_twist(
    stamp_ns: int, linear: ArrayLike, angular: ArrayLike, *, frame_id: str = ""
) -> bytes:
    """Encode a ``geometry_msgs/TwistStamped``: linear (3,) [m/s], angular (3,) [rad/s]."""
    v, w = xyz(linear, "linear"), xyz(angular, "angular")
    sec, nanosec = _stamp(stamp_ns)
    frame = strings((frame_id,), "frame_id")[0]
    return pack_stamped_doubles(sec, nanosec, frame, (*v, *w))


def encode_wrench(
    stamp_ns: int, force: ArrayLike, torque: ArrayLike, *, frame_id: str = ""
) -> bytes:
    """Encode a ``geometry_msgs/WrenchStamped``: force (3,) [N], torque (3,) [N·m]."""
    f, tau = xyz(force, "force"), xyz(torque, "torque")
    sec, nanosec = _stamp(stamp_ns)
    frame = strings((frame_id,), "frame_id")[0]
    payload = pack_wrench_stamped(sec, nanosec, frame, f, tau)
    if recent.active():
        force_view, torque_view = wrench_arrays(payload)  # read-only, as decoded ones
        value = WrenchData(operator.index(stamp_ns), force_view, torque_view, frame_id)
        _WRENCHES.remember(payload, value)
    return payload


def encode_joy(
    stamp_ns: int, buttons: ArrayLike, axes: ArrayLike = (), *, frame_id: str = ""
) -> bytes:
    """Encode a ``sensor_msgs/Joy``: buttons (m,) int32, axes (k,) float32."""
    axes64 = vector(axes, "axes")
    if np.any(np.abs(axes64) > _FLOAT32_MAX):
        raise NonFiniteError(f"axes: {axes64.tolist()} overflow float32 (max {_FLOAT32_MAX:g})")
    btn = int32_vector(buttons, "buttons")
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
    known = _JOINT_STATES.recall(data)
    if known is not None:
        return known
    msg = _deserialize(data, t.JOINT_STATE)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    names = tuple(msg.name)
    arrays = received_vectors((msg.position, msg.velocity, msg.effort))
    if arrays is None:  # copied and checked one by one, which says what is wrong
        arrays = [vector(msg.position, "position"), vector(msg.velocity, "velocity")]
        arrays.append(vector(msg.effort, "effort"))
    check_joint_lengths(len(names), arrays)
    position, velocity, effort = arrays
    return JointStateData(stamp_ns, names, position, velocity, effort, frame_id)


def decode_pose(data: Bytes) -> PoseData:
    """Decode a ``geometry_msgs/PoseStamped``; the quaternion must be unit (renormalised)."""
    msg = _deserialize(data, t.POSE_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    p, o = msg.pose.position, msg.pose.orientation
    q = unit_quaternion(vector((o.x, o.y, o.z, o.w), "orientation", 4))
    return PoseData(stamp_ns, received_xyz(p.x, p.y, p.z, "position"), q, frame_id)


def decode_twist(data: Bytes) -> TwistData:
    """Decode a ``geometry_msgs/TwistStamped``."""
    msg = _deserialize(data, t.TWIST_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    tw = msg.twist
    return TwistData(stamp_ns, _from3(tw.linear, "linear"), _from3(tw.angular, "angular"), frame_id)


def decode_wrench(data: Bytes) -> WrenchData:
    """Decode a ``geometry_msgs/WrenchStamped``."""
    known = _WRENCHES.recall(data)
    if known is not None:
        return known
    msg = _deserialize(data, t.WRENCH_STAMPED)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    w = msg.wrench
    return WrenchData(stamp_ns, _from3(w.force, "force"), _from3(w.torque, "torque"), frame_id)


def decode_joy(data: Bytes) -> JoyData:
    """Decode a ``sensor_msgs/Joy``."""
    msg = _deserialize(data, t.JOY)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    buttons = readonly(np.array(msg.buttons, dtype=np.int32))
    return JoyData(stamp_ns, buttons, vector(msg.axes, "axes"), frame_id)


# dVRK pedal events: released, pressed, quick tap.
PEDAL_BUTTON_VALUES: Final = tuple(sorted(PEDAL_BUTTON.values()))


def decode_pedal(data: Bytes) -> JoyData:
    """Decode a dVRK pedal event: a ``sensor_msgs/Joy`` whose ``buttons[0]`` is one of
    :data:`PEDAL_BUTTON_VALUES`.

    Any other Joy is refused rather than read as released: for the clutch or the
    operator-present pedal, "released" starts motion.

    Raises:
        InvalidFieldError: no buttons, or ``buttons[0]`` outside the valid values.
    """
    joy = decode_joy(data)
    if len(joy.buttons) == 0 or int(joy.buttons[0]) not in PEDAL_BUTTON_VALUES:
        raise InvalidFieldError(
            f"pedal buttons = {joy.buttons.tolist()}; valid: buttons[0] in "
            f"{PEDAL_BUTTON_VALUES} (released, pressed, quick tap)"
        )
    return joy


def decode_operating_state(data: Bytes) -> OperatingStateData:
    """Decode a ``crtk_msgs/OperatingState``."""
    msg = _deserialize(data, t.OPERATING_STATE)
    stamp_ns, frame_id = _stamp_frame(msg.header)
    _check_state(msg.state)
    return OperatingStateData(stamp_ns, msg.state, bool(msg.is_homed), bool(msg.is_busy), frame_id)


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
    sec, nanosec = _stamp(stamp_ns)
    return t.Header(t.Time(sec, nanosec), strings((frame_id,), "frame_id")[0])


def _stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp in [ns], checked to fit the message's int32 seconds."""
    try:
        ns = operator.index(stamp_ns)
    except TypeError as exc:
        raise InvalidFieldError(f"stamp_ns: expected an integer [ns], got {stamp_ns!r}") from exc
    sec, nanosec = divmod(ns, _NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise InvalidFieldError(f"stamp_ns = {ns}: seconds {sec} outside int32")
    return sec, nanosec


def _stamp_frame(header: Any) -> tuple[int, str]:
    sec, nanosec = int(header.stamp.sec), int(header.stamp.nanosec)
    if nanosec >= _NS_PER_S:
        raise InvalidFieldError(f"header.stamp.nanosec = {nanosec}; valid: [0, 999999999]")
    return sec * _NS_PER_S + nanosec, header.frame_id


def _from3(v: Any, name: str) -> NDArray[np.float64]:
    return received_xyz(v.x, v.y, v.z, name)


def _check_state(state: object) -> None:
    if state not in OPERATING_STATES:
        raise InvalidFieldError(
            f"OperatingState.state = {state!r}; valid: {', '.join(OPERATING_STATES)}"
        )
