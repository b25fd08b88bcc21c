"""pvf.node: in-order FIFO inboxes, and nodes that borrow a session (the in-process system).

Loopback router on a free port, scouting off; waits are conditions with 5 s timeouts.
"""

from __future__ import annotations

import threading

import pytest

from hal.crtk import codec
from pvf.channels import FifoChannel, ReceivedSample
from pvf.keys import Keys
from pvf.node import Inbox, Node, borrowing, crtk_stamp_s
from pvf.zenoh_session import (
    free_loopback_port,
    loopback_router_settings,
    open_session,
    wait_until,
)

TIMEOUT_S = 5.0


def _fifo_inbox(stamps_ms: list[int]) -> Inbox[codec.JointStateData]:
    box: Inbox[codec.JointStateData] = Inbox("k", codec.decode_joint_state, crtk_stamp_s)
    box.channel = FifoChannel()
    for ms in stamps_ms:
        payload = codec.encode_joint_state(ms * 1_000_000, [], [float(ms)])
        box.channel.put(ReceivedSample("k", payload, None, 0))
    return box


def test_a_fifo_inbox_waits_in_order_and_leaves_later_samples_queued() -> None:
    box = _fifo_inbox([1, 2, 3])
    got = box.wait_stamp(0.002, TIMEOUT_S)
    assert got is not None and got.stamp_ns == 2_000_000  # the first one stamped ≥ 2 ms
    again = box.wait_stamp(0.002, TIMEOUT_S)
    assert again is got  # already satisfied: nothing more taken
    assert isinstance(box.channel, FifoChannel) and len(box.channel) == 1
    last = box.wait_newer(0.002, TIMEOUT_S)
    assert last is not None and last.stamp_ns == 3_000_000
    assert box.wait_newer(0.003, 0.01) is None  # nothing newer: times out


def test_a_fifo_inbox_counts_a_bad_sample_and_waits_past_it() -> None:
    box = _fifo_inbox([])
    box.channel.put(ReceivedSample("k", b"\x00\x01\x00\x00bad", None, 0))
    box.channel.put(ReceivedSample("k", codec.encode_joint_state(10**6, [], [1.0]), None, 0))
    got = box.wait_stamp(0.001, TIMEOUT_S)
    assert got is not None and got.stamp_ns == 1_000_000
    assert box.rejected == 1


@pytest.mark.integration
def test_nodes_borrowing_a_session_share_it_and_never_close_it() -> None:
    keys = Keys(namespace="test601")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("a", None, keys, session=session) as a:
            box = a.inbox("test601/x", codec.decode_joint_state, crtk_stamp_s)
            a.announce()

            def in_thread() -> None:  # a node made inside borrowing() borrows too
                with borrowing(session), Node("b", None, keys) as b:
                    assert b.borrowed
                    b.control_publisher("test601/x").put(codec.encode_joint_state(5, [], [1.0]))
                    b.announce()
                    seen = [
                        str(r.ok.key_expr)
                        for r in session.liveliness().get(keys.alive_all, timeout=2.0)
                        if r.ok is not None
                    ]
                    assert sorted(seen) == ["test601/pvf/alive/a", "test601/pvf/alive/b"]

            th = threading.Thread(target=in_thread)
            th.start()
            th.join(TIMEOUT_S)
            value = box.wait_stamp(0.0, TIMEOUT_S)
            assert value is not None and value.stamp_ns == 5
        assert not session.is_closed()  # borrowed: still open for its owner
        left = [
            r.ok for r in session.liveliness().get(keys.alive_all, timeout=2.0) if r.ok is not None
        ]
        assert left == []  # both tokens undeclared
        session.put("test601/x", codec.encode_joint_state(6, [], [2.0]))
        assert not wait_until(lambda: box.channel.received > 1, 0.2)  # subscriber undeclared


def test_a_node_needs_settings_or_a_session() -> None:
    with pytest.raises(TypeError, match="settings"), Node("c", None, Keys()):
        pass
