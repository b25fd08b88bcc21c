"""The robot-side command watchdog: when it holds an arm, and the hold on the wire.

The dVRK keeps its last servo command (review finding: nothing on the robot's side held an
arm whose master crashed or whose link was cut). Pure core first, on a synthetic clock;
then the service over a loopback session, with the master's liveliness token going, and
the simulator taking a CRTK hold. Waits are on conditions with timeouts.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from hal.crtk import codec
from hal.crtk import types as ros
from hal.crtk.command_codec import decode_hold, encode_hold
from hal.crtk.errors import MalformedMessageError
from hal.dvrk.command_watchdog import CommandWatch, Trip
from hal.dvrk.watchdog_service import WatchdogConfig, WatchdogService
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.node import Node
from pvf.service import serve
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session, wait_until

TIMEOUT_S = 10.0


def test_a_watch_trips_once_when_commands_stop_and_rearms_when_they_come_again() -> None:
    w = CommandWatch(timeout_s=0.03)
    assert w.check(100.0) is Trip.NONE  # never armed: no stream to watch yet
    for i in range(10):
        w.command(1.0 + 0.001 * i)
        assert w.check(1.0 + 0.001 * i) is Trip.NONE
    assert w.check(1.009 + 0.029) is Trip.NONE  # within the timeout: still live
    assert w.check(1.009 + 0.031) is Trip.STALE
    assert w.check(5.0) is Trip.NONE and w.trips == 1  # once per trip
    w.command(1.009)  # the same sample read again: no re-arm
    assert w.check(5.0) is Trip.NONE and w.trips == 1
    w.command(5.0)
    assert w.check(5.05) is Trip.STALE and w.trips == 2


def test_a_producer_that_goes_trips_once_and_the_stream_stays_watched() -> None:
    w = CommandWatch(timeout_s=0.03)
    w.producer(True)
    w.command(1.0)
    w.producer(False)
    assert w.check(1.001) is Trip.PRODUCER_GONE
    # Commands still flow (another publisher, late samples): the stream is watched still,
    # and its stopping trips it (review finding: the watch stayed blind until the token
    # came back); the token's going does not trip it a second time.
    w.command(1.002)
    assert w.check(1.01) is Trip.NONE
    assert w.check(1.002 + 0.031) is Trip.STALE
    w.producer(True)  # restarted
    w.command(1.2)
    assert w.check(1.2) is Trip.NONE
    w.producer(False)  # and gone again: trips again
    assert w.check(1.201) is Trip.PRODUCER_GONE and w.trips == 3


def test_a_watch_stands_down_while_the_arm_takes_no_commands() -> None:
    # Review finding: a slave stops commanding a busy PSM on purpose (homing, moving on
    # its own); the watch held it 30 ms later, and the dVRK's hold aborts that motion.
    w = CommandWatch(timeout_s=0.03)
    w.arm_state(True)
    w.command(1.0)
    w.arm_state(False)  # busy
    assert w.check(2.0) is Trip.NONE
    w.command(2.0)  # commands while it is not ready do not arm it
    assert w.check(3.0) is Trip.NONE
    w.arm_state(True)
    w.command(3.0)
    assert w.check(3.031) is Trip.STALE


@pytest.mark.parametrize("bad", [0.0, -0.01, 1.5, float("nan")])
def test_a_watch_timeout_out_of_range_is_refused_with_the_range(bad: float) -> None:
    with pytest.raises(ValueError, match=r"valid: \(0, 1\]"):
        CommandWatch(timeout_s=bad)


def test_the_hold_is_a_std_msgs_empty_byte_for_byte() -> None:
    expected = bytes(ros.TYPESTORE.serialize_cdr(ros.Empty(0), ros.EMPTY, little_endian=True))
    assert encode_hold() == expected
    assert decode_hold(expected) is True
    with pytest.raises(MalformedMessageError):
        decode_hold(b"\x00\x01\x00\x00")  # the header alone


def test_the_service_holds_the_mtm_when_the_master_goes_and_the_psm_when_it_stops() -> None:
    keys = Keys(namespace="test_watchdog")
    mtm, psm = load_arm("mtm"), load_arm("psm")
    holds: dict[str, int] = {"mtm": 0, "psm": 0}
    with open_session(loopback_router_settings(free_loopback_port())) as session:

        def counter(arm: str):  # type: ignore[no-untyped-def]
            def on_hold(sample) -> None:  # type: ignore[no-untyped-def]
                holds[arm] += decode_hold(sample.payload.to_bytes())

            return on_hold

        subs = [
            session.declare_subscriber(key, counter(arm))
            for arm, key in (("mtm", keys.mtm.hold), ("psm", keys.psm.hold))
        ]
        stop = threading.Event()
        with Node("watchdog", None, keys, session=session) as node:
            # A long timeout: only the master's token going can trip the MTM's watch early.
            dog = WatchdogService(node, WatchdogConfig(timeout_s=0.5))
            th = threading.Thread(target=serve, args=(node, dog, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                with Node("master", None, keys, session=session) as master:
                    master.announce()
                    assert wait_until(lambda: dog._alive.get("master") is True, TIMEOUT_S)
                    tau = codec.encode_joint_state(1, mtm.joint_names, [], [], np.zeros(7))
                    q = codec.encode_joint_state(1, psm.joint_names, np.zeros(6))
                    session.put(keys.mtm.servo_jf, tau)
                    session.put(keys.psm.servo_jp, q)  # no slave token: armed all the same
                    assert wait_until(lambda: all(w.watch.armed for w in dog.watched), TIMEOUT_S)
                    assert holds == {"mtm": 0, "psm": 0}
                # The master's node closed: its token went, the MTM is held at once.
                assert wait_until(lambda: holds["mtm"] == 1, TIMEOUT_S), holds
                # The PSM's stream stopped too: held once its timeout has passed.
                assert wait_until(lambda: holds["psm"] == 1, TIMEOUT_S), holds
            finally:
                stop.set()
                th.join(TIMEOUT_S)
        for sub in subs:
            sub.undeclare()
    assert dog.holds_sent == 2
    # The MTM's by its producer's token (its timeout, 0.5 s, could have done it too), the
    # PSM's by its timeout (no slave token was ever seen).
    assert [w.watch.last_trip for w in dog.watched] == [Trip.PRODUCER_GONE, Trip.STALE]


def test_the_service_takes_the_arms_operating_state() -> None:
    keys = Keys(namespace="test_watchdog_state")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        stop = threading.Event()
        with Node("watchdog", None, keys, session=session) as node:
            dog = WatchdogService(node)
            th = threading.Thread(target=serve, args=(node, dog, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                busy = codec.encode_operating_state(1, "ENABLED", True, True)
                session.put(keys.psm.operating_state, busy)
                psm = dog.watched[1].watch
                assert wait_until(lambda: psm.arm_ready is False, TIMEOUT_S)
                assert dog.watched[0].watch.arm_ready is None  # the MTM's: never heard
            finally:
                stop.set()
                th.join(TIMEOUT_S)


def test_the_simulator_takes_a_crtk_hold_as_the_dvrk_would() -> None:
    import zenoh

    from hal.mujoco.runner import SimRunner
    from hal.mujoco.scenario import load_scenario
    from hal.mujoco.zenoh_server import SimServer
    from pvf.zenoh_session import build_config, loopback_client_settings

    port = free_loopback_port()
    keys = Keys(namespace="test_sim_hold")
    server = SimServer(
        SimRunner(load_scenario("default")),
        loopback_router_settings(port),
        keys,
        lockstep=True,
        wait_for_commands=False,
    )
    with server, zenoh.open(build_config(loopback_client_settings(port))) as session:
        session.put(keys.mtm.hold, encode_hold())

        def tick_until_taken() -> bool:
            server.run(1)
            return server.stats.crtk_holds >= 1

        assert wait_until(tick_until_taken, TIMEOUT_S)
        server.run(5)
    assert server.stats.crtk_holds == 1  # taken once, then no more


@pytest.mark.parametrize("while_", ["stale", "not_ready"])
def test_a_token_that_goes_while_the_watch_is_down_trips_nothing_later(while_: str) -> None:
    # Review finding: the token's going was carried over a stale trip (a cut link: the
    # lease expires after the stream stopped) or a busy arm, and tripped a hold on the first
    # command after re-arming, with commands flowing.
    w = CommandWatch(timeout_s=0.03)
    w.producer(True)
    w.arm_state(True)
    w.command(1.0)
    if while_ == "stale":
        assert w.check(1.05) is Trip.STALE
    else:
        w.arm_state(False)
    w.producer(False)
    w.arm_state(True)
    for i in range(10):  # commands back (before the token): the stream is live
        w.command(2.0 + 0.001 * i)
        assert w.check(2.0 + 0.001 * i) is Trip.NONE
    assert w.check(2.009 + 0.031) is Trip.STALE  # and still watched


def test_the_service_can_be_told_to_ignore_the_arms_state() -> None:
    # Review finding: a slave told to ignore an unreliable operating state commanded the
    # PSM, while the watchdog stood down on that state: the PSM went unwatched.
    keys = Keys(namespace="test_watchdog_ignore")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        stop = threading.Event()
        with Node("watchdog", None, keys, session=session) as node:
            dog = WatchdogService(node, WatchdogConfig(follow_arm_state=False))
            th = threading.Thread(target=serve, args=(node, dog, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                busy = codec.encode_operating_state(1, "ENABLED", True, True)
                session.put(keys.psm.operating_state, busy)
                q = codec.encode_joint_state(1, load_arm("psm").joint_names, np.zeros(6))
                session.put(keys.psm.servo_jp, q)
                psm = dog.watched[1].watch
                assert wait_until(lambda: psm.last_trip is Trip.STALE, TIMEOUT_S)
                assert psm.arm_ready is None  # the state was never taken
            finally:
                stop.set()
                th.join(TIMEOUT_S)


@pytest.mark.parametrize("kind", ["no_effort", "wrong_size", "psm_names", "replayed"])
def test_commands_the_arm_cannot_use_do_not_keep_the_watch_from_holding(kind: str) -> None:
    # Fuzz finding: the watch was re-armed by any JointState on servo_jf, so a stream of
    # ones with no effort, too few efforts, another arm's joint names, or one old payload
    # replayed over and over kept the MTM on its last torque with no hold. Now only a
    # command the arm can use, newer than the last, re-arms it. Waits on the hold.
    keys = Keys(namespace=f"test_watchdog_unusable_{kind}")
    mtm, psm = load_arm("mtm"), load_arm("psm")
    holds: list[int] = []
    valid = codec.encode_joint_state(1_000_000, mtm.joint_names, [], [], np.zeros(7))
    bad = {
        "no_effort": codec.encode_joint_state(2_000_000, mtm.joint_names, np.zeros(7)),
        "wrong_size": codec.encode_joint_state(2_000_000, mtm.joint_names[:3], [], [], [0.0] * 3),
        "psm_names": codec.encode_joint_state(2_000_000, psm.joint_names, [], [], np.zeros(6)),
        "replayed": valid,
    }[kind]
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        sub = session.declare_subscriber(keys.mtm.hold, lambda s: holds.append(1))
        stop = threading.Event()
        with Node("watchdog", None, keys, session=session) as node:
            dog = WatchdogService(node)  # 30 ms
            th = threading.Thread(target=serve, args=(node, dog, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                session.put(keys.mtm.servo_jf, valid)
                mtm_watch = dog.watched[0].watch
                assert wait_until(lambda: mtm_watch.armed, TIMEOUT_S)
                # The unusable commands keep coming, one every ~2 ms, until the hold.
                for _ in range(int(TIMEOUT_S / 0.002)):
                    session.put(keys.mtm.servo_jf, bad)
                    if wait_until(lambda: bool(holds), 0.002):
                        break
                assert holds and mtm_watch.last_trip is Trip.STALE
            finally:
                stop.set()
                th.join(TIMEOUT_S)
        sub.undeclare()
    if kind != "replayed":
        assert dog.watched[0].inbox.rejected > 0  # refused by the decoder, counted


def test_an_old_operating_state_replayed_does_not_stand_the_watch_down() -> None:
    # Fuzz finding: a "DISABLED" stamped 10 s before the MTM's commands stood the watch
    # down (and the master stopped commanding), while the real arm, still enabled, kept
    # its last torque. A state more than EVENT_REPLAY_S behind the arm's clock (its newest
    # command's stamp) is refused and counted; the watch then holds when the commands stop.
    keys = Keys(namespace="test_watchdog_old_state")
    mtm = load_arm("mtm")
    holds: list[int] = []
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        sub = session.declare_subscriber(keys.mtm.hold, lambda s: holds.append(1))
        stop = threading.Event()
        with Node("watchdog", None, keys, session=session) as node:
            dog = WatchdogService(node)
            th = threading.Thread(target=serve, args=(node, dog, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                watched = dog.watched[0]
                for k in range(3):  # the arm's clock at 10 s
                    tau = codec.encode_joint_state(
                        10_000_000_000 + k * 1_000_000, mtm.joint_names, [], [], np.zeros(7)
                    )
                    session.put(keys.mtm.servo_jf, tau)
                    t_k = 10.0 + k * 1e-3
                    assert wait_until(lambda t_k=t_k: watched.clock.ref_s >= t_k, TIMEOUT_S)
                old = codec.encode_operating_state(0, "DISABLED", True, False)
                session.put(keys.mtm.operating_state, old)
                assert wait_until(lambda: watched.state.rejected == 1, TIMEOUT_S)
                assert watched.watch.arm_ready is not False  # still watched ...
                assert wait_until(lambda: bool(holds), TIMEOUT_S)  # ... held as they stop
            finally:
                stop.set()
                th.join(TIMEOUT_S)
        sub.undeclare()
    assert watched.watch.last_trip is Trip.STALE


def test_a_command_far_after_the_last_one_seen_rearms_the_watch() -> None:
    # Review finding: through a stamp gate, a command 40 ms after the last one the watch
    # saw (its own loop late: a GC pause, a busy core) was held back, not taken as one,
    # and the watch tripped a hold with commands flowing. Any newer command re-arms it.
    keys = Keys(namespace="test_watchdog_late_check")
    mtm = load_arm("mtm")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("watchdog", None, keys, session=session, ordered=True) as node:
            dog = WatchdogService(node)
            watched = dog.watched[0]
            arrivals = []
            for stamp_ms in (1, 41):  # the samples between them were never looked at
                tau = codec.encode_joint_state(
                    stamp_ms * 1_000_000, mtm.joint_names, [], [], np.zeros(7)
                )
                session.put(keys.mtm.servo_jf, tau)
                assert wait_until(lambda s=stamp_ms: watched.inbox.poll() is not None
                                  and watched.inbox.poll().stamp_ns == s * 1_000_000, TIMEOUT_S)  # type: ignore[union-attr]  # fmt: skip
                dog.step(0.0)
                arrivals.append(watched.inbox.received_mono_s)
            assert watched.clock.ref_s == 0.041
            assert watched.watch.last_command_s == arrivals[-1] and dog.holds_sent == 0


class _SteppedWatchdog:
    """A watchdog service stepped by hand on a loopback session (no thread): each
    message is put, then one check runs. For the MTM's watch; times in [s]."""

    def __init__(self, session, dog: WatchdogService, keys: Keys) -> None:  # type: ignore[no-untyped-def]
        self.session, self.dog, self.keys = session, dog, keys
        self.watched = dog.watched[0]
        self._names = load_arm("mtm").joint_names

    def command(self, t_s: float) -> None:
        js = codec.encode_joint_state(round(t_s * 1e9), self._names, [], [], np.zeros(7))
        self._put(self.keys.mtm.servo_jf, js)

    def state(self, t_s: float, name: str) -> None:
        payload = codec.encode_operating_state(round(t_s * 1e9), name, True, False)
        self._put(self.keys.mtm.operating_state, payload)

    def _put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)
        self.dog.step(0.0)


@contextlib.contextmanager
def _stepped_watchdog(namespace: str) -> Iterator[_SteppedWatchdog]:
    keys = Keys(namespace=namespace)
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("watchdog", None, keys, session=session, ordered=True) as node:
            yield _SteppedWatchdog(session, WatchdogService(node), keys)


def test_a_state_heard_before_a_restarted_clock_is_confirmed_is_taken_once_it_is() -> None:
    # Review finding: after the arm's clock went back, an "ENABLED" stamped on the new
    # clock, heard before its first commands, was refused as a replay for good (the
    # dVRK sends states on change only): the watch stood down and never held. It is kept
    # and judged again once the new clock's commands confirm it.
    with _stepped_watchdog("test_watchdog_state_restart") as rig:
        watched = rig.watched
        rig.command(100.0)
        rig.state(100.0, "DISABLED")
        assert watched.watch.arm_ready is False
        rig.state(3.0, "ENABLED")
        assert watched.state.rejected == 1 and watched.watch.arm_ready is False
        rig.command(3.001)
        rig.command(3.002)  # the new clock, confirmed
        assert watched.clock.restarts == 1 and watched.watch.arm_ready is True
        assert watched.watch.armed


@pytest.mark.parametrize("case", ["replayed_pair", "old_clock_state"])
def test_a_refused_disabled_is_never_revived_by_a_restart(case: str) -> None:
    # Review findings: a state refused as old was judged again after any restart: a
    # replayed pair of old commands (confirming a "restart" to 90 s) revived a replayed
    # "DISABLED" stamped 90 s, and after a real restart to 3 s an old clock's "DISABLED"
    # (98 s, now far ahead) was taken; the watch stood down and never held. Only a state
    # that lets the arm be commanded, stamped on the new clock, is judged again.
    with _stepped_watchdog(f"test_watchdog_revive_{case}") as rig:
        watched = rig.watched
        for k in range(1, 6):
            rig.command(100.0 + 0.001 * k)
        old_t, again = (90.0, (90.0, 90.001)) if case == "replayed_pair" else (98.0, (3.0, 3.001))
        rig.state(old_t, "DISABLED")
        assert watched.state.rejected == 1 and watched.watch.arm_ready is not False
        for t in again:
            rig.command(t)
        assert watched.clock.restarts == 1
        assert watched.watch.arm_ready is not False and watched.watch.armed


def test_a_refused_enabled_is_judged_by_where_the_new_clock_stood_when_it_arrived() -> None:
    # Review finding: judged against a fixed 1 s window about the restarted clock's
    # stamp, an "ENABLED" heard 1.5 s before the new clock's first commands stayed
    # refused (the dVRK sends states on change only), and that watch never armed. Times
    # [s]: the state stamped 3.0 arrived at 50.0 (monotonic); the command confirming the
    # new clock, stamped 4.502, arrived at 51.5.
    from hal.dvrk.watchdog_service import of_the_new_clock

    enabled = codec.decode_operating_state(
        codec.encode_operating_state(3_000_000_000, "ENABLED", True, False)
    )
    disabled = codec.decode_operating_state(
        codec.encode_operating_state(3_000_000_000, "DISABLED", True, False)
    )
    assert of_the_new_clock(enabled, 50.0, 4.502, 51.5)
    assert not of_the_new_clock(disabled, 50.0, 4.502, 51.5)  # would stand the watch down
    assert not of_the_new_clock(enabled, 51.49, 4.502, 51.5)  # stamped 1.5 s before it came
