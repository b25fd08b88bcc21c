"""Latency by stamp matching (pvf.stamp_latency): exact arithmetic, no clocks involved."""

import pytest

from hal.crtk.codec import encode_joint_state, encode_joy
from hal.crtk.types import JOINT_STATE, JOY
from pvf import messages as m
from pvf.stamp_latency import StampLatency, sample_stamp_ns
from pvf.topics import TopicType


def test_stamps_are_read_from_cdr_headers_and_json_times():
    js = encode_joint_state(1_234_567_000, ["a"], [0.0], [0.0], [0.0])
    assert sample_stamp_ns(js, TopicType("cdr", JOINT_STATE)) == 1_234_567_000
    tick = m.encode(m.SimTick(t_s=1.234567, seq=0, tick=1234))
    assert sample_stamp_ns(tick, TopicType("json", "SimTick", m.SimTick)) == 1_234_567_000


def test_garbage_has_no_stamp():
    assert sample_stamp_ns(b"\x00\x01\x00", TopicType("cdr", JOINT_STATE)) is None
    assert sample_stamp_ns(b"{not json", TopicType("json", "SimTick", m.SimTick)) is None
    assert sample_stamp_ns(b'{"t_s": "soon"}', TopicType("json", "SimTick", m.SimTick)) is None
    # Review finding: JSON nested past the parser's depth raised RecursionError in
    # `pvf status`'s Zenoh callback (a traceback per sample, the stream's rate lost).
    deep = b"[" * 100_000 + b"]" * 100_000
    assert sample_stamp_ns(deep, TopicType("json", "VFState", m.VFState)) is None


def test_stamps_round_to_the_microsecond():
    joy = encode_joy(1_000_000_400, [1])  # 400 ns rounds down
    assert sample_stamp_ns(joy, TopicType("cdr", JOY)) == 1_000_000_000


def test_latency_is_the_arrival_gap_for_the_same_stamp():
    lat = StampLatency("ref")
    for k in range(100):
        stamp = k * 1_000_000
        lat.add("ref", stamp, 10_000_000 + stamp)
        lat.add("cmd", stamp, 10_000_000 + stamp + 250_000 + (k % 2) * 100_000)
    p50, p99 = lat.percentiles_s("cmd")
    assert p50 == pytest.approx(0.30e-3, abs=1e-9)  # half 250 µs, half 350 µs
    assert p99 == pytest.approx(0.35e-3, abs=1e-9)
    lat.add("late", 999_999_999, 0)  # no reference with that stamp: not counted
    assert lat.percentiles_s("late") is None
    lat.clear()
    assert lat.percentiles_s("cmd") is None
