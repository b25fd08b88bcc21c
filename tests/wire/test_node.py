"""pvf.node: in-order FIFO inboxes, and nodes that borrow a session (the in-process system).

Loopback router on a free port, scouting off; waits are conditions with 5 s timeouts.
"""

from __future__ import annotations

import threading

import pytest
import zenoh

from hal.crtk import codec
from pvf.channels import FifoChannel, ReceivedSample
from pvf.input_health import InputHealth, input_health
from pvf.keys import Keys
from pvf.node import Inbox, Node, crtk_stamp_s
from pvf.stamp_gate import StampGate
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
    return _refill(box, stamps_ms)


def _refill(box: Inbox[codec.JointStateData], stamps_ms: list[int]) -> Inbox[codec.JointStateData]:
    """``box`` with samples stamped ``stamps_ms`` [ms] queued."""
    for ms in stamps_ms:
        payload = codec.encode_joint_state(ms * 1_000_000, [], [float(ms)])
        box.channel.put(ReceivedSample("k", payload, None, 0))
    return box


def _gate_after(t_s: float) -> StampGate:
    """A stream's gate that has served a sample stamped ``t_s`` [s]."""
    gate = StampGate(0.01, 0.5)
    gate.admit(t_s)
    return gate


def test_a_fifo_inbox_waits_in_order_and_leaves_later_samples_queued() -> None:
    box = _fifo_inbox([1, 2, 3])
    got = box.wait_stamp(0.002, TIMEOUT_S)
    assert got is not None and got.stamp_ns == 2_000_000  # the first one stamped ≥ 2 ms
    again = box.wait_stamp(0.002, TIMEOUT_S)
    assert again is got  # already satisfied: nothing more taken
    assert isinstance(box.channel, FifoChannel) and len(box.channel) == 1
    gate = _gate_after(0.002)
    last = box.wait_next(gate, TIMEOUT_S)
    assert last is not None and last.stamp_ns == 3_000_000
    gate.admit(0.003)
    assert box.wait_next(gate, 0.01) is None  # nothing newer: times out


def test_a_fifo_inbox_with_no_time_to_wait_still_reaches_a_queued_sample() -> None:
    # The one-thread lockstep waits with a zero timeout: what is queued must still count.
    box = _fifo_inbox([1, 2, 3])
    got = box.wait_stamp(0.003, timeout_s=0.0)
    assert got is not None and got.stamp_ns == 3_000_000
    assert box.wait_next(_gate_after(0.003), timeout_s=0.0) is None  # nothing newer queued


def test_wait_window_passes_over_a_sample_stamped_past_it_counting_it() -> None:
    box = _fifo_inbox([1, 300, 2, 3])  # stamps [ms]; 300: ahead of its stream
    got = box.wait_window(0.002, 0.012, timeout_s=0.0)
    assert got is not None and got.stamp_ns == 2_000_000
    assert box.rejected == 1 and "ran ahead of the one due" in box.last_error
    assert box.value is got  # the refused one never was the value
    assert box.wait_window(0.002, 0.012, timeout_s=0.0) is got  # in order: nothing more taken


def test_poll_through_takes_events_up_to_the_tick_and_leaves_later_ones_pending() -> None:
    box = _fifo_inbox([1, 3, 4])  # stamps [ms]
    got = box.poll_through(0.002, same_clock_s=1.0)
    assert got is not None and got.stamp_ns == 1_000_000  # the 3 ms event waits
    assert box.poll_through(0.002, same_clock_s=1.0) is got  # nothing due: unchanged
    got = box.poll_through(0.004, same_clock_s=1.0)
    assert got is not None and got.stamp_ns == 4_000_000  # both now due, in order
    assert box.pending is None and len(box.channel) == 0


def test_poll_through_takes_an_event_from_another_clock_at_once() -> None:
    box = _fifo_inbox([5000])  # stamped 5 s, seen at a tick of 2 ms: not this clock
    got = box.poll_through(0.002, same_clock_s=1.0)
    assert got is not None and got.stamp_ns == 5_000_000_000


def test_poll_through_refuses_an_old_event_replayed_on_this_clock() -> None:
    # Fault campaign finding: a "released" 4 s old, replayed while the clutch was held,
    # was applied (the PSM followed 0.8 s while clutched). Within the window behind the
    # tick an event is still applied (same_clock_s = 50 ms here).
    box = _fifo_inbox([1000, 3990])  # stamps [ms], seen at the tick of 4.0 s
    got = box.poll_through(4.0, same_clock_s=0.05)
    assert got is not None and got.stamp_ns == 3_990_000_000  # 10 ms late: applied
    assert box.rejected == 1 and "older than the last tick" in box.last_error
    # Real time (same_clock_s = 0): stamps of other hosts' clocks say nothing; all taken.
    box = _fifo_inbox([4000, 1000])
    assert box.poll_through(4.0, same_clock_s=0.0).stamp_ns == 1_000_000_000  # type: ignore[union-attr]
    assert box.rejected == 0


def test_real_time_events_are_taken_at_once_but_an_old_one_replayed_is_refused() -> None:
    # Fuzz finding: in real time nothing bounded an event's age, so a "released" clutch
    # stamped 10 s before the arm's sample made the PSM follow while the clutch was held,
    # and an old "DISABLED" stopped the master commanding an enabled MTM. Pedals and
    # operating states come from the console that stamps the arm's samples: an event
    # more than EVENT_REPLAY_S (1 s) behind is refused; one ahead is taken at once.
    from pvf.node import EVENT_REPLAY_S, event_window

    window = event_window(lockstep=False)
    assert window == (0.0, EVENT_REPLAY_S) and event_window(lockstep=True)[1] > 0.0
    box = _fifo_inbox([14_000, 5_000, 14_500, 20_000])  # stamps [ms], seen at 15.0 s
    got = box.poll_through(15.0, *window)
    assert got is not None and got.stamp_ns == 20_000_000_000  # ahead: not waited for
    assert box.rejected == 1 and "older than the last tick" in box.last_error  # the 5 s one


def test_an_event_sent_during_a_gap_of_the_loops_stream_is_late_not_old() -> None:
    # Review finding: measured from the tick that ends a 1.2 s gap, a clutch press sent
    # during it (and held) was refused as a replay, and the PSM followed while the clutch
    # was held. The bound runs from the last tick polled (0.05 s here).
    from pvf.node import event_window

    box = _fifo_inbox([])
    assert box.poll_through(0.05, *event_window(lockstep=False)) is None
    box = _refill(box, [60])  # the press, stamped 60 ms, taken at the tick of 1.29 s
    got = box.poll_through(1.29, *event_window(lockstep=False))
    assert got is not None and got.stamp_ns == 60_000_000 and box.rejected == 0


def test_an_event_older_than_the_one_in_force_is_refused_unless_the_clock_restarted() -> None:
    # Review finding: a "released" stamped 0.1 s, arriving after a "pressed" of 0.6 s,
    # overrode it. On a restarted clock (the event in force stamped after the tick) the
    # new clock's events are judged by the replay bound alone.
    from pvf.node import event_window

    window = event_window(lockstep=False)
    box = _fifo_inbox([600, 100])
    got = box.poll_through(0.65, *window)
    assert got is not None and got.stamp_ns == 600_000_000
    assert box.rejected == 1 and "older than the one in force" in box.last_error
    # Two publishers (the console, `pvf pedal` on a host 80 ms ahead): taken as they come.
    skewed = _fifo_inbox([100_080, 100_050])
    got = skewed.poll_through(100.05, *window)
    assert got is not None and got.stamp_ns == 100_050_000_000 and skewed.rejected == 0
    # Review finding: within that skew, a late duplicate of a release (9.95 s, after the
    # press of 10.0 s) overrode the press. The same stamp again is refused.
    dup = _fifo_inbox([9_950, 10_000, 9_950])
    got = dup.poll_through(10.1, *window)
    assert got is not None and got.stamp_ns == 10_000_000_000
    assert dup.rejected == 1 and "already taken" in dup.last_error
    restarted = _fifo_inbox([60_000])
    restarted.poll_through(60.0, *window)
    restarted = _refill(restarted, [900])  # the clock back at 1 s: a new event at 0.9 s
    got = restarted.poll_through(1.0, *window)
    assert got is not None and got.stamp_ns == 900_000_000 and restarted.rejected == 0


def test_a_latched_event_is_in_force_for_its_tick_before_the_newest() -> None:
    # Review finding: a press and a release taken in one tick (a stalled loop) read as
    # released, and the teleop never anchored again. Latched on the press: the press is
    # in force at this tick, the release from the next.
    box = _fifo_inbox([100, 200])

    def pressed(v):  # (here: the 100 ms sample stands for the press)
        return v.stamp_ns == 100_000_000

    got = box.poll_through(0.3, 0.0, 1.0, latch=pressed)
    assert got is not None and got.stamp_ns == 100_000_000
    got = box.poll_through(0.301, 0.0, 1.0, latch=pressed)
    assert got is not None and got.stamp_ns == 200_000_000


def test_poll_through_counts_a_bad_sample_and_needs_a_stamped_fifo() -> None:
    box = _fifo_inbox([])
    box.channel.put(ReceivedSample("k", b"\x00\x01\x00\x00bad", None, 0))
    assert box.poll_through(0.002, same_clock_s=1.0) is None and box.rejected == 1
    with pytest.raises(TypeError, match="FIFO"):
        Inbox("k", codec.decode_joint_state, crtk_stamp_s).poll_through(0.0, 1.0)


def test_a_fifo_inbox_counts_a_bad_sample_and_waits_past_it() -> None:
    box = _fifo_inbox([])
    box.channel.put(ReceivedSample("k", b"\x00\x01\x00\x00bad", None, 0))
    box.channel.put(ReceivedSample("k", codec.encode_joint_state(10**6, [], [1.0]), None, 0))
    got = box.wait_stamp(0.001, TIMEOUT_S)
    assert got is not None and got.stamp_ns == 1_000_000
    assert box.rejected == 1


def test_input_health_sums_rejections_and_drops_and_names_the_newest_rejection() -> None:
    small, latest = _fifo_inbox([]), Inbox("j", codec.decode_joint_state, crtk_stamp_s)
    small.channel = FifoChannel(capacity=2)
    boxes = [small, latest]
    assert input_health(boxes) == InputHealth(0, 0, "")
    for ms in (1, 2, 3, 4, 5):  # three more than the queue holds: the oldest go
        payload = codec.encode_joint_state(ms * 1_000_000, [], [float(ms)])
        small.channel.put(ReceivedSample("k", payload, None, 0))
        latest.channel.put(ReceivedSample("j", payload, None, 0))  # newest-only: no loss
    assert small.dropped == 3 and latest.dropped == 0
    got = small.wait_stamp(0.0, TIMEOUT_S)
    assert got is not None and got.stamp_ns == 4_000_000  # what was kept, in order
    latest.channel.put(ReceivedSample("j", b"\x00\x01\x00\x00bad", None, 0))
    latest.poll()
    health = input_health(boxes)
    assert (health.rejected, health.dropped) == (1, 3)
    assert health.last_error.startswith("j: ") and "JointState" in health.last_error
    small.channel.put(ReceivedSample("k", b"{}", None, 0))
    small.poll()  # the 5 ms sample, still queued
    small.poll()
    health = input_health(boxes)
    assert health.rejected == 2 and health.last_error.startswith("k: ")  # now k's, newest
    # The newest by when it happened, not by the inboxes' order: j rejects again.
    latest.channel.put(ReceivedSample("j", b"\x00\x01\x00\x00bad", None, 0))
    latest.poll()
    assert input_health(boxes).last_error.startswith("j: ")
    assert input_health(boxes[::-1]).last_error.startswith("j: ")


@pytest.mark.integration
def test_nodes_borrowing_a_session_share_it_and_never_close_it() -> None:
    keys = Keys(namespace="test601")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("a", None, keys, session=session) as a:
            box = a.inbox("test601/x", codec.decode_joint_state, crtk_stamp_s)
            a.announce()

            seen: list[str] = []

            def in_thread() -> None:  # another thread's node on the same session
                with Node("b", None, keys, session=session) as b:
                    seen.append(f"borrowed={b.borrowed}")
                    b.control_publisher("test601/x").put(codec.encode_joint_state(5, [], [1.0]))
                    b.announce()
                    seen.extend(
                        str(r.ok.key_expr)
                        for r in session.liveliness().get(keys.alive_all, timeout=2.0)
                        if r.ok is not None
                    )

            th = threading.Thread(target=in_thread)
            th.start()
            th.join(TIMEOUT_S)
            assert sorted(seen) == [
                "borrowed=True",
                "test601/pvf/alive/a",
                "test601/pvf/alive/b",
            ]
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


@pytest.mark.integration
def test_a_polled_node_reads_zenoh_queues_in_order_or_the_newest() -> None:
    keys = Keys(namespace="test602")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("p", None, keys, session=session, polled=True) as node:
            fifo = node.inbox("test602/a", codec.decode_joint_state, crtk_stamp_s, fifo=True)
            latest = node.inbox("test602/b", codec.decode_joint_state, crtk_stamp_s)
            for ms in (1, 2, 3):
                for key in ("test602/a", "test602/b"):
                    session.put(key, codec.encode_joint_state(ms * 1_000_000, [], [1.0]))
            # In process the samples are delivered within put: no waiting needed.
            got = [fifo.wait_next(_gate_after(t), timeout_s=0.0) for t in (0.0, 0.001, 0.002)]
            assert [g.stamp_ns for g in got if g is not None] == [1_000_000, 2_000_000, 3_000_000]
            newest = latest.wait_next(_gate_after(0.0), timeout_s=0.0)
            assert newest is not None and newest.stamp_ns == 3_000_000  # the ring of one
            session.put("test602/a", b"\x00\x01\x00\x00garbage")
            assert fifo.poll() is got[-1] and fifo.rejected == 1


def test_an_ordered_node_has_an_event_in_its_inbox_before_the_sample_sent_after_it() -> None:
    """The lockstep's pedal rule (an event stamped at tick t is seen with tick t's joint
    states) needs the samples of one link to reach the node's inboxes in the order sent,
    across subscribers. A lockstep-like exchange: the producer sends event k, then sample
    k, then waits for the consumer, who must find event k already in its inbox when it
    takes sample k. (Without ``ordered``, each subscriber hands off to a thread of its own:
    here 71 and 112 of 1000 events came late.)"""
    from pvf.zenoh_session import loopback_client_settings

    keys = Keys(namespace="test606")
    port = free_loopback_port()
    n, late = 1000, []
    with (
        open_session(loopback_router_settings(port)) as router,
        Node("a", loopback_client_settings(port), keys, ordered=True) as node,
    ):
        event = node.inbox("test606/event", codec.decode_joy, crtk_stamp_s)
        js = node.inbox("test606/js", codec.decode_joint_state, crtk_stamp_s, fifo=True)
        node.announce()
        assert wait_until(lambda: any(router.liveliness().get(keys.alive_all, timeout=1.0)), 5)
        ev_pub = router.declare_publisher("test606/event")
        js_pub = router.declare_publisher("test606/js")
        taken = threading.Semaphore(0)

        def produce() -> None:
            for k in range(n):
                ev_pub.put(codec.encode_joy(k * 1_000_000, [1]))
                js_pub.put(codec.encode_joint_state(k * 1_000_000, [], [float(k)]))
                if not taken.acquire(timeout=TIMEOUT_S):
                    return

        producer = threading.Thread(target=produce)
        producer.start()
        try:
            for k in range(n):
                got = js.wait_stamp(k * 1e-3, TIMEOUT_S)
                assert got is not None and got.stamp_ns == k * 1_000_000
                ev = event.poll()
                if ev is None or ev.stamp_ns != k * 1_000_000:
                    late.append(k)
                taken.release()
        finally:
            taken.release()
            producer.join(TIMEOUT_S)
    assert late == []


def test_pedal_events_are_never_dropped_on_congestion_and_measurements_may_be() -> None:
    # Real time: a 1 kHz stream drops a sample rather than block a loop; an event (a
    # pedal, sent once per change) blocks rather than be lost.
    keys = Keys(namespace="test602")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("sim", None, keys, session=session) as node:
            event = node.event_publisher(keys.footpedals.clutch)
            stream = node.control_publisher(keys.psm.measured_js)
            assert event.congestion_control == zenoh.CongestionControl.BLOCK
            assert event.priority == zenoh.Priority.REAL_TIME
            assert stream.congestion_control == zenoh.CongestionControl.DROP
