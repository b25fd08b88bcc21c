"""The hand-packed CDR (JointState, WrenchStamped, PoseStamped, TwistStamped) is byte for byte
what rosbags writes."""

from __future__ import annotations

import numpy as np
import pytest

from hal.crtk import codec, recent
from hal.crtk import types as t
from hal.crtk.cdr_pack import joint_state_layout, pack_wrench_stamped
from hal.crtk.errors import InvalidFieldError, NonFiniteError

SEED = 11


def _rosbags(sec: int, nanosec: int, frame: str, names: list[str], arrays: list) -> bytes:
    msg = t.JointState(t.Header(t.Time(sec, nanosec), frame), names, *arrays)
    return bytes(t.TYPESTORE.serialize_cdr(msg, t.JOINT_STATE, little_endian=True))


def test_random_joint_states_pack_as_rosbags_serializes_them() -> None:
    rng = np.random.default_rng(SEED)
    alphabet = [*"abcdefghij_/0123456789", "é", "→"]  # multi-byte UTF-8 too
    for _ in range(500):
        n = int(rng.integers(0, 9))
        names = ["".join(rng.choice(alphabet, int(rng.integers(0, 7)))) for _ in range(n)]
        frame = "".join(rng.choice(alphabet, int(rng.integers(0, 9))))
        lengths = [int(rng.choice([0, n])) for _ in range(3)] if n else [0, 3, 0]
        arrays = [rng.normal(scale=10.0 ** rng.uniform(-6, 6), size=k) for k in lengths]
        sec = int(rng.integers(-(2**31), 2**31))
        nanosec = int(rng.integers(0, 10**9))
        # The encoder's own path: the remembered layout, packing the arrays' floats.
        layout = joint_state_layout(frame, tuple(names), tuple(len(a) for a in arrays))
        got = layout.pack(sec, nanosec, [a.tolist() for a in arrays])
        assert got == _rosbags(sec, nanosec, frame, names, arrays)


@pytest.mark.parametrize("names", [[], ["j"], ["outer_yaw", "outer_pitch", "insertion"]])
def test_the_encoder_round_trips_through_rosbags_decoding(names: list[str]) -> None:
    q = np.arange(len(names) or 2, dtype=float) * 0.1
    payload = codec.encode_joint_state(1_234_567_891, names, q, frame_id="PSM1")
    msg = t.TYPESTORE.deserialize_cdr(payload, t.JOINT_STATE)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 234_567_891)
    assert msg.header.frame_id == "PSM1" and list(msg.name) == names
    np.testing.assert_array_equal(msg.position, q)
    assert msg.velocity.size == 0 and msg.effort.size == 0


def test_a_sender_repeating_its_names_tuple_gets_rosbags_bytes_and_the_same_checks() -> None:
    # The second send of a names tuple takes the encoder's remembered layout (no re-check
    # of the names): its bytes, decoded views and rejections must be the first send's.
    rng = np.random.default_rng(SEED + 2)
    names = ("outer_yaw", "outer_pitch", "insertion")
    with recent.sharing():
        for _ in range(50):
            arrays = [rng.normal(size=3) for _ in range(3)]
            stamp_ns = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
            sec, nanosec = divmod(stamp_ns, 10**9)
            payload = codec.encode_joint_state(stamp_ns, names, *arrays, frame_id="PSM1")
            assert payload == _rosbags(sec, nanosec, "PSM1", list(names), arrays)
            js = codec.decode_joint_state(payload)
            assert js.stamp_ns == stamp_ns and js.names == names and js.frame_id == "PSM1"
            for got, want in zip((js.position, js.velocity, js.effort), arrays, strict=True):
                np.testing.assert_array_equal(got, want)
                assert not got.flags.writeable
    q = np.zeros(3)
    codec.encode_joint_state(0, names, q, q, q)  # remembered, with no frame
    nan = np.array([0.0, np.nan, 0.0])
    with pytest.raises(NonFiniteError):
        codec.encode_joint_state(0, names, nan, q, q)
    big = np.array([1e308, 1e308, 0.0])  # finite entries whose sum overflows: sent as is
    assert codec.encode_joint_state(0, names, big, q, q) == _rosbags(
        0, 0, "", list(names), [big, q, q]
    )
    with pytest.raises(InvalidFieldError):
        codec.encode_joint_state(0, names, np.zeros(4), q, q)
    with pytest.raises(InvalidFieldError):
        codec.encode_joint_state(2**31 * 10**9, names, q, q, q)  # seconds beyond int32
    # Other dtypes and stamp types take the full path: the same bytes as float64 / int.
    want = codec.encode_joint_state(5, names, q + 1.0, q, q)
    assert codec._joint_state_fast(5, names, q + 1.0, q, q, "") == want  # taken: the bytes
    assert codec.encode_joint_state(np.int64(5), names, q + 1.0, q, q) == want
    assert codec.encode_joint_state(5, names, np.ones(3, np.float32), q, q) == want
    assert codec.encode_joint_state(5, list(names), q + 1.0, q, q) == want
    assert codec.encode_joint_state(5, names, q + 1.0, q, q, frame_id="x") != want
    # Arrays not sent, as the master's torque and the slave's setpoint streams send them:
    codec.encode_joint_state(5, names, q + 1.0)  # remembered with these lengths
    for empty in ((), []):
        got = codec.encode_joint_state(5, names, q + 1.0, empty, empty)
        assert got == _rosbags(0, 5, "", list(names), [q + 1.0, np.zeros(0), np.zeros(0)])
        assert codec._joint_state_fast(5, names, q + 1.0, empty, empty, "") == got
    codec.encode_joint_state(5, names, [], [], q + 2.0)  # the master's torque layout
    with recent.sharing():
        for arrays in ((q + 1.0, (), ()), ((), (), q + 2.0)):
            payload = codec.encode_joint_state(7, names, *arrays)
            js = codec.decode_joint_state(payload)  # the views of the span, from memory
            for got_a, sent in zip((js.position, js.velocity, js.effort), arrays, strict=True):
                np.testing.assert_array_equal(got_a, np.asarray(sent, dtype=float))
    with pytest.raises(InvalidFieldError):  # a non-empty list is no array not sent
        codec.encode_joint_state(5, names, q + 1.0, [0.0], ())
    # A sender building a new tuple per call churns the remembered layouts, bounded, and
    # the first sender's bytes stay right after its own layout made room for others.
    for k in range(3 * codec._SENT_LAYOUTS_MAX):
        codec.encode_joint_state(5, tuple(list(names)), q + k)  # (tuple(t) is t)
    assert len(codec._SENT_LAYOUTS) <= codec._SENT_LAYOUTS_MAX
    assert codec.encode_joint_state(5, names, q + 1.0, q, q) == want


def test_random_wrenches_pack_as_rosbags_serializes_them() -> None:
    rng = np.random.default_rng(SEED)
    alphabet = [*"abcdefghij_/0123456789", "é"]
    for _ in range(300):
        frame = "".join(rng.choice(alphabet, int(rng.integers(0, 12))))
        fx, fy, fz, tx, ty, tz = rng.normal(scale=[10.0] * 3 + [0.1] * 3).tolist()
        f, tau = (fx, fy, fz), (tx, ty, tz)
        sec, nanosec = int(rng.integers(-(2**31), 2**31)), int(rng.integers(0, 10**9))
        msg = t.WrenchStamped(
            t.Header(t.Time(sec, nanosec), frame), t.Wrench(t.Vector3(*f), t.Vector3(*tau))
        )
        want = bytes(t.TYPESTORE.serialize_cdr(msg, t.WRENCH_STAMPED, little_endian=True))
        assert pack_wrench_stamped(sec, nanosec, frame, f, tau) == want


def test_random_poses_and_twists_pack_as_rosbags_serializes_them() -> None:
    rng = np.random.default_rng(SEED + 1)
    alphabet = [*"abcdefghij_/0123456789", "é"]
    for _ in range(300):
        frame = "".join(rng.choice(alphabet, int(rng.integers(0, 12))))
        stamp_ns = int(rng.integers(-(2**31), 2**31)) * 10**9 + int(rng.integers(0, 10**9))
        sec, nanosec = divmod(stamp_ns, 10**9)
        header = t.Header(t.Time(sec, nanosec), frame)
        p = rng.normal(scale=0.1, size=3)
        axis = rng.normal(size=3)
        q = np.append(axis / np.linalg.norm(axis) * np.sin(0.4), np.cos(0.4))  # unit, w > 0
        pose = t.PoseStamped(header, t.Pose(t.Point(*p), t.Quaternion(*q)))
        want = bytes(t.TYPESTORE.serialize_cdr(pose, t.POSE_STAMPED, little_endian=True))
        assert codec.encode_pose(stamp_ns, p, quaternion_xyzw=q, frame_id=frame) == want
        v, w = rng.normal(size=3), rng.normal(size=3)
        twist = t.TwistStamped(header, t.Twist(t.Vector3(*v), t.Vector3(*w)))
        want = bytes(t.TYPESTORE.serialize_cdr(twist, t.TWIST_STAMPED, little_endian=True))
        assert codec.encode_twist(stamp_ns, v, w, frame_id=frame) == want
