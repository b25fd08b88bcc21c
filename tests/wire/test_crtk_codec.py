"""CRTK CDR codec: round trips, rosbags cross-checks, and rejection of bad payloads.

Hypothesis runs derandomised with the seeds given per test; float fields round-trip
exactly (CDR stores float64 / float32 bit for bit); rotations within 1e-12.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from hal.crtk import codec as c
from hal.crtk import types as t
from hal.crtk.errors import InvalidFieldError, MalformedMessageError, NonFiniteError, WireError

CDR_LE = b"\x00\x01\x00\x00"
Decoder = Callable[[Any], Any]
FAST = settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
stamps = st.integers(min_value=-(2**31) * 10**9, max_value=(2**31 - 1) * 10**9 + 999_999_999)
texts = st.text(st.characters(exclude_categories=["Cs"], exclude_characters="\x00"), max_size=12)
vec3 = st.lists(finite, min_size=3, max_size=3)


@st.composite
def joint_states(draw: st.DrawFn) -> dict[str, object]:
    n = draw(st.integers(0, 9))
    arr = st.lists(finite, min_size=n, max_size=n)
    return {
        "stamp_ns": draw(stamps),
        "names": draw(st.one_of(st.just([]), st.lists(texts, min_size=n, max_size=n))),
        "position": draw(st.one_of(st.just([]), arr)),
        "velocity": draw(st.one_of(st.just([]), arr)),
        "effort": draw(st.one_of(st.just([]), arr)),
        "frame_id": draw(texts),
    }


@st.composite
def unit_quaternions(draw: st.DrawFn) -> np.ndarray:
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return q / np.linalg.norm(q)


def ros(data: bytes, typename: str) -> Any:
    """The message rosbags' own deserializer reads from ``data``."""
    return t.TYPESTORE.deserialize_cdr(data, typename)


# ------------------------------------------------------------------ round trips


@seed(101)
@FAST
@given(joint_states())
def test_joint_state_round_trip_and_rosbags_view(js: dict[str, object]) -> None:
    data = c.encode_joint_state(**js)  # type: ignore[arg-type]
    assert data[:4] == CDR_LE
    out = c.decode_joint_state(data)
    assert out.stamp_ns == js["stamp_ns"]
    assert out.names == tuple(js["names"])  # type: ignore[arg-type]
    assert out.frame_id == js["frame_id"]
    for field in ("position", "velocity", "effort"):
        np.testing.assert_array_equal(getattr(out, field), np.asarray(js[field], dtype=float))
        assert not getattr(out, field).flags.writeable
    # The same bytes, read by rosbags' own deserializer, are that sensor_msgs/JointState.
    msg = ros(data, "sensor_msgs/msg/JointState")
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == js["stamp_ns"]
    assert 0 <= msg.header.stamp.nanosec < 10**9
    assert list(msg.name) == list(js["names"])  # type: ignore[call-overload]
    np.testing.assert_array_equal(msg.position, np.asarray(js["position"], dtype=float))


@seed(102)
@FAST
@given(stamps, vec3, unit_quaternions(), texts)
def test_pose_round_trip_quaternion_and_rotation(
    stamp_ns: int, p: list[float], q: np.ndarray, frame: str
) -> None:
    data = c.encode_pose(stamp_ns, p, quaternion_xyzw=q, frame_id=frame)
    assert data[:4] == CDR_LE
    out = c.decode_pose(data)
    assert (out.stamp_ns, out.frame_id) == (stamp_ns, frame)
    np.testing.assert_array_equal(out.position, p)
    np.testing.assert_allclose(out.quaternion_xyzw, q, rtol=0, atol=1e-15)
    msg = ros(data, "geometry_msgs/msg/PoseStamped")
    o = msg.pose.orientation
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], q, rtol=0, atol=1e-15)
    assert msg.header.frame_id == frame
    # Rotation-matrix path: R → wire → R within 1e-12.
    R = c.quaternion_to_rotation(q)
    out_r = c.decode_pose(c.encode_pose(stamp_ns, p, R))
    np.testing.assert_allclose(out_r.rotation, R, rtol=0, atol=1e-12)
    assert out_r.quaternion_xyzw[3] >= 0.0


def test_big_endian_cdr_is_accepted() -> None:
    data = c.encode_joint_state(3, ["a", "b"], [1.5, -2.0], [], [0.25, 0.0])
    be = bytes(
        t.TYPESTORE.serialize_cdr(ros(data, t.JOINT_STATE), t.JOINT_STATE, little_endian=False)
    )
    assert be[:4] == b"\x00\x00\x00\x00"
    out = c.decode_joint_state(be)
    assert (out.stamp_ns, out.names) == (3, ("a", "b"))
    np.testing.assert_array_equal(out.position, [1.5, -2.0])
    np.testing.assert_array_equal(out.effort, [0.25, 0.0])


def test_rotation_to_quaternion_all_shepperd_branches() -> None:
    # 180° turns about x, y, z exercise the three non-trace branches; identity the trace one.
    for R in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        q = c.rotation_to_quaternion(R)
        np.testing.assert_allclose(c.quaternion_to_rotation(q), R, rtol=0, atol=1e-15)


@seed(103)
@FAST
@given(stamps, vec3, vec3, texts)
def test_twist_and_wrench_round_trip(
    stamp_ns: int, a: list[float], b: list[float], frame: str
) -> None:
    tw = c.decode_twist(c.encode_twist(stamp_ns, a, b, frame_id=frame))
    np.testing.assert_array_equal(tw.linear, a)
    np.testing.assert_array_equal(tw.angular, b)
    assert (tw.stamp_ns, tw.frame_id) == (stamp_ns, frame)
    data = c.encode_wrench(stamp_ns, a, b, frame_id=frame)
    wr = c.decode_wrench(data)
    np.testing.assert_array_equal(wr.force, a)
    np.testing.assert_array_equal(wr.torque, b)
    msg = ros(data, "geometry_msgs/msg/WrenchStamped")
    assert [msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z] == a
    assert [msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z] == b
    msg_t = ros(c.encode_twist(stamp_ns, a, b), t.TWIST_STAMPED)
    assert [msg_t.twist.angular.x, msg_t.twist.angular.y, msg_t.twist.angular.z] == b


@seed(104)
@FAST
@given(
    stamps,
    st.lists(st.integers(-(2**31), 2**31 - 1), max_size=6),
    st.lists(finite32, max_size=6),
)
def test_joy_round_trip(stamp_ns: int, buttons: list[int], axes: list[float]) -> None:
    data = c.encode_joy(stamp_ns, buttons, axes)
    out = c.decode_joy(data)
    assert out.stamp_ns == stamp_ns
    assert out.buttons.tolist() == buttons
    assert out.axes.tolist() == axes  # float32 values are exact in float64
    msg = ros(data, "sensor_msgs/msg/Joy")
    assert msg.buttons.dtype == np.int32
    assert msg.buttons.tolist() == buttons
    assert msg.axes.dtype == np.float32
    assert msg.axes.tolist() == axes


@seed(105)
@FAST
@given(stamps, st.sampled_from(c.OPERATING_STATES), st.booleans(), st.booleans(), texts)
def test_operating_state_round_trip(
    stamp_ns: int, state: str, homed: bool, busy: bool, frame: str
) -> None:
    data = c.encode_operating_state(stamp_ns, state, homed, busy, frame_id=frame)
    assert data[:4] == CDR_LE
    out = c.decode_operating_state(data)
    assert out == c.OperatingStateData(stamp_ns, state, homed, busy, frame)
    msg = ros(data, "crtk_msgs/msg/OperatingState")
    assert (msg.state, msg.is_homed, msg.is_busy, msg.header.frame_id) == (
        state,
        homed,
        busy,
        frame,
    )


def test_pedal_joy_exact_bytes() -> None:
    # sensor_msgs/Joy, stamp 1.5 s, frame "", axes [], buttons [1]: hand-checked CDR layout.
    data = c.encode_joy(1_500_000_000, [1])
    expected = (
        CDR_LE
        + struct.pack("<iI", 1, 500_000_000)
        + struct.pack("<I", 1)
        + b"\x00"
        + b"\x00" * 3  # align to 4
        + struct.pack("<I", 0)  # axes: []
        + struct.pack("<Ii", 1, 1)  # buttons: [1]
    )
    assert data == expected


def test_types_are_the_same_in_humble_and_jazzy() -> None:
    humble = get_typestore(Stores.ROS2_HUMBLE)
    standard = [n for n in t.CRTK_TYPES if n != t.OPERATING_STATE]  # crtk_msgs: registered
    for name in (*standard, "std_msgs/msg/Header", "geometry_msgs/msg/Pose"):
        assert humble.fielddefs[name] == t.TYPESTORE.fielddefs[name], name
    assert all(name in t.TYPESTORE.cache for name in t.CRTK_TYPES)  # code generated at import
    fields = [f[0] for f in t.TYPESTORE.fielddefs["crtk_msgs/msg/OperatingState"][1]]
    assert fields == ["header", "state", "is_homed", "is_busy"]


# ------------------------------------------------------------------ malformed payloads


VALID: dict[Decoder, bytes] = {
    c.decode_joint_state: c.encode_joint_state(7, ["a", "b"], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]),
    c.decode_pose: c.encode_pose(7, [1.0, 2.0, 3.0], quaternion_xyzw=[0, 0, 0, 1]),
    c.decode_twist: c.encode_twist(7, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]),
    c.decode_wrench: c.encode_wrench(7, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]),
    c.decode_joy: c.encode_joy(7, [1, 0], [0.5]),
    c.decode_operating_state: c.encode_operating_state(7, "ENABLED", True, False),
}


@pytest.mark.parametrize("decode", list(VALID), ids=lambda f: f.__name__)
def test_every_truncation_and_bad_header_is_malformed(decode: Decoder) -> None:
    data = VALID[decode]
    for n in range(len(data)):
        with pytest.raises(MalformedMessageError):
            decode(data[:n])
    with pytest.raises(MalformedMessageError):
        decode(data + b"\x00" * 8)  # more than CDR's ≤ 3 padding bytes
    with pytest.raises(MalformedMessageError):
        decode(b"\x00\x02" + data[2:])  # unknown encapsulation
    with pytest.raises(MalformedMessageError):
        decode("not bytes")
    # Mutable buffers decode to the same values.
    assert decode(bytearray(data)).stamp_ns == decode(memoryview(data)).stamp_ns == 7


@seed(106)
@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.sampled_from(list(VALID)), st.binary(max_size=96), st.booleans())
def test_garbage_raises_typed_error_or_decodes_to_valid_data(
    decode: Decoder, tail: bytes, hdr: bool
) -> None:
    data = (CDR_LE + tail) if hdr else tail
    try:
        out = decode(data)
    except WireError:
        return
    # Never garbage: whatever decodes is finite and consistent.
    for value in out:  # the decoded record's fields (a named tuple)
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.isfinite(value).all()


def _replace_double(data: bytes, old: float, new: float) -> bytes:
    i = data.index(struct.pack("<d", old))
    return data[:i] + struct.pack("<d", new) + data[i + 8 :]


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_on_the_wire_is_rejected(bad: float) -> None:
    js = c.encode_joint_state(1, ["a"], [1.25], [], [])
    with pytest.raises(NonFiniteError):
        c.decode_joint_state(_replace_double(js, 1.25, bad))
    pose = c.encode_pose(1, [1.25, 0, 0], quaternion_xyzw=[0, 0, 0, 1])
    with pytest.raises(NonFiniteError):
        c.decode_pose(_replace_double(pose, 1.25, bad))
    wr = c.encode_wrench(1, [0, 0, 1.25], [0, 0, 0])
    with pytest.raises(NonFiniteError):
        c.decode_wrench(_replace_double(wr, 1.25, bad))
    joy = c.encode_joy(1, [], [1.25])
    i = joy.index(struct.pack("<f", 1.25))
    with pytest.raises(NonFiniteError):
        c.decode_joy(joy[:i] + struct.pack("<f", bad) + joy[i + 4 :])


def _raw(msg: object, typename: str) -> bytes:
    return bytes(t.TYPESTORE.serialize_cdr(msg, typename))


def test_well_formed_but_invalid_fields_are_rejected() -> None:
    hdr = t.Header(t.Time(0, 0), "")
    three = np.zeros(3)
    with pytest.raises(InvalidFieldError, match="names=2"):
        c.decode_joint_state(
            _raw(t.JointState(hdr, ["a", "b"], three, three[:0], three[:0]), t.JOINT_STATE)
        )
    with pytest.raises(InvalidFieldError):
        c.decode_joint_state(
            _raw(t.JointState(hdr, [], three, np.zeros(2), three[:0]), t.JOINT_STATE)
        )
    pose = t.PoseStamped(hdr, t.Pose(t.Point(0, 0, 0), t.Quaternion(0, 0, 0, 0)))
    with pytest.raises(InvalidFieldError, match="norm"):
        c.decode_pose(_raw(pose, t.POSE_STAMPED))
    with pytest.raises(InvalidFieldError, match="valid: DISABLED"):
        c.decode_operating_state(
            _raw(t.OperatingState(hdr, "HOMING", False, False), t.OPERATING_STATE)
        )
    late = t.Header(t.Time(0, 1_000_000_000), "")
    with pytest.raises(InvalidFieldError, match="nanosec"):
        c.decode_operating_state(_raw(t.OperatingState(late, "ENABLED", 1, 0), t.OPERATING_STATE))


def test_encoders_reject_bad_inputs_without_freezing_callers_arrays() -> None:
    q = np.array([0.0, 0.0, 0.0, 1.0])
    c.encode_pose(0, np.zeros(3), quaternion_xyzw=q)
    assert q.flags.writeable  # the caller's array is untouched
    cases = [
        (NonFiniteError, lambda: c.encode_joint_state(0, ["a"], [np.nan])),
        (InvalidFieldError, lambda: c.encode_joint_state(0, ["a", "b"], [1.0])),
        (InvalidFieldError, lambda: c.encode_joint_state(0, "ab", [1.0, 2.0])),
        (InvalidFieldError, lambda: c.encode_joint_state(0, ["a\x00"], [1.0])),
        (InvalidFieldError, lambda: c.encode_joint_state(0.5, [], [])),  # type: ignore[arg-type]
        (InvalidFieldError, lambda: c.encode_joint_state(2**31 * 10**9, [], [])),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0], quaternion_xyzw=q)),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0, 0])),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0, 0], np.eye(3), quaternion_xyzw=q)),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0, 0], 2 * np.eye(3))),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0, 0], np.diag([1.0, 1, -1]))),
        (InvalidFieldError, lambda: c.encode_pose(0, [0, 0, 0], quaternion_xyzw=[0, 0, 0, 2])),
        (NonFiniteError, lambda: c.encode_twist(0, [0, 0, np.inf], [0, 0, 0])),
        (InvalidFieldError, lambda: c.encode_wrench(0, [0, 0, 0], np.zeros((3, 1)))),
        (NonFiniteError, lambda: c.encode_joy(0, [], [1e39])),  # overflows float32
        (InvalidFieldError, lambda: c.encode_joy(0, [2**31], [])),
        (InvalidFieldError, lambda: c.encode_joy(0, [2**70], [])),
        (InvalidFieldError, lambda: c.encode_joy(0, [1.5], [])),
        (InvalidFieldError, lambda: c.encode_joy(0, [[1], [0]], [])),
        (
            InvalidFieldError,
            lambda: c.encode_joint_state(0, [], np.zeros(t.MAX_SEQUENCE_LENGTH + 1)),
        ),
        (InvalidFieldError, lambda: c.encode_operating_state(0, "enabled", True, False)),
    ]
    for error, call in cases:
        with pytest.raises(error):
            call()


@pytest.mark.parametrize("buttons", [[0], [1], [2], [1, 5]])
def test_a_pedal_event_decodes(buttons):
    joy = c.decode_pedal(c.encode_joy(7, buttons))
    assert joy.buttons.tolist() == buttons


@pytest.mark.parametrize("buttons", [[], [7], [-1], [3, 1]])
def test_a_joy_that_is_no_pedal_event_is_refused_naming_the_valid_values(buttons):
    # Read as "released" before (review): for the clutch, that starts motion.
    with pytest.raises(c.InvalidFieldError, match=r"valid: buttons\[0\] in \(0, 1, 2\)"):
        c.decode_pedal(c.encode_joy(7, buttons))
