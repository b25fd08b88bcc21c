"""The simulated dVRK served over Zenoh on the CRTK keys, as a real dVRK would be.

Per tick k (time t_k) the server publishes the measurements (:mod:`sim_measurements`:
pedal changes, measured_js, measured_cp, the trocar wrench, truth, tick), takes the commands
(MTM servo_jf, PSM servo_jp), applies them and steps the world. In lockstep it waits for
the commands due at t_k (servo_jf stamped t_k, servo_jp stamped t_{k-1}: see
``psm_command_delay_ticks``), so a run is deterministic and as fast as the controllers;
in real time it steps on the wall clock and applies the newest commands.

Commands are validated twice: the CDR decoder rejects malformed or non-finite payloads,
the simulated device rejects wrong sizes and out-of-range values; both are counted and
never applied. A command stream that goes stale (``watchdog_s``, dVRK: 30 ms) makes the
arm hold its position, as the dVRK's watchdog does.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import zenoh

from hal.crtk import codec
from hal.crtk.command_codec import decode_hold
from hal.lifecycle import Lifecycle
from hal.mujoco.errors import SimError
from hal.mujoco.runner import SimRunner
from hal.mujoco.sim_measurements import Measurements
from pvf.keys import Keys
from pvf.node import Inbox, Node, crtk_stamp_s
from pvf.zenoh_session import ZenohSettings, live_services

SERVICE = "sim"
NS_PER_S = 1_000_000_000
# How far after the current tick a command may be stamped: the master's stop torque is
# stamped 1 µs after the measurement it answers, so that the arm takes it as the newer.
FUTURE_TOLERANCE_S = 1e-5


@dataclass
class ServerStats:
    """Counters of one run."""

    ticks: int = 0
    lockstep_timeouts: int = 0
    rejected_commands: int = 0
    watchdog_holds: int = 0
    crtk_holds: int = 0  # CRTK hold commands taken (e.g. from a robot-side watchdog)
    crtk_holds_ignored: int = 0  # ... received in a deterministic lockstep run
    clamped_commands: int = 0  # applied, but clamped to the joint or effort limits
    wall_s: float = 0.0  # wall-clock time of the tick loop
    last_error: str = ""

    def real_time_factor(self, dt_s: float) -> float:
        """Simulated time over wall time of the tick loop."""
        return self.ticks * dt_s / self.wall_s if self.wall_s > 0 else float("nan")


@dataclass
class _Command:
    inbox: Inbox[codec.JointStateData]
    last_t: float = -1.0  # stamp of the newest command handled (applied or refused) [s]
    applied_t: float = -float("inf")  # stamp of the newest command applied [s]
    holding: bool = False  # the watchdog fired: the arm holds until commands come again


class SimServer(Lifecycle):
    """Wrap a :class:`SimRunner` with the CRTK topics; call :meth:`run` in a thread."""

    def __init__(
        self,
        runner: SimRunner,
        settings: ZenohSettings,
        keys: Keys,
        *,
        lockstep: bool = True,
        wait_for_commands: bool = True,
        command_timeout_s: float = 2.0,
        watchdog_s: float = 0.03,
        truth_every: int = 10,
        slow_every: int = 10,
        psm_command_delay_ticks: int = 1,
        probe: Callable[[int], None] | None = None,
        session: zenoh.Session | None = None,
        polled: bool = False,
    ):
        self.runner = runner
        self.keys = keys
        self.lockstep = lockstep
        self.wait_for_commands = wait_for_commands
        self.command_timeout_s = command_timeout_s
        self.watchdog_s = watchdog_s
        self.truth_every = truth_every
        self.psm_command_delay_ticks = psm_command_delay_ticks
        self.slow_every = slow_every  # PSM measured_cp and the sim tick: nobody needs 1 kHz
        # Benchmarks only (off when None): called with tick k's stamp [ns] right before its
        # measurements are published, e.g. to time command latency (bench/loop_latency.py).
        self.probe = probe
        # The in-process cooperative lockstep: runs every service's step for this tick
        # after its measurements are out, on this thread (pvf.system).
        self.after_publish: Callable[[], None] | None = None
        self.stats = ServerStats()
        self._device_rejected = 0  # commands the simulated devices refused (size, range)
        # session: borrow an open one (the in-process system) instead of opening one;
        # polled: its command inboxes are read without callbacks (the one-thread lockstep).
        self.node = Node(SERVICE, settings, keys, session=session, polled=polled)

    def connect(self) -> None:
        """Open the session, declare publishers and command inboxes, announce ``sim``."""
        node, k = self.node, self.keys
        node.connect()
        try:
            self._declare(node, k)
        except BaseException:
            node.close()  # a half-opened server must not leak its session
            raise

    def _declare(self, node: Node, k: Keys) -> None:
        self.measurements = Measurements(
            node, k, self.lockstep, truth_every=self.truth_every, slow_every=self.slow_every
        )
        self._pub = self.measurements.pub  # (tests wait on these publishers' subscribers)
        self._jf = _Command(node.inbox(k.mtm.servo_jf, codec.decode_joint_state, crtk_stamp_s))
        # Lockstep: the PSM setpoint applied at t_k is exactly the one stamped t_{k-delay};
        # a slave that already answered t_k must not have it replaced by the newer one
        # (which one won would depend on thread timing), hence every sample, in order.
        in_order = self.lockstep and self.wait_for_commands
        self._jp = _Command(
            node.inbox(k.psm.servo_jp, codec.decode_joint_state, crtk_stamp_s, fifo=in_order)
        )
        # CRTK hold, as the dVRK takes it (a robot-side watchdog sends it): the arm stops
        # where it is until a servo command newer than the last one comes.
        self._holds = [
            (node.inbox(k.mtm.hold, decode_hold), self._jf, self.runner.mtm),
            (node.inbox(k.psm.hold, decode_hold), self._jp, self.runner.psm),
        ]
        self._holds_seen_s = [-float("inf")] * len(self._holds)
        node.announce()
        self.runner.connect()

    def close(self) -> None:
        """Disconnect the simulated devices and close the session (idempotent)."""
        try:
            self.runner.close()
        finally:
            self.node.close()

    def run(
        self,
        n_ticks: int,
        stop: threading.Event | None = None,
        require: Sequence[str] = (),
        require_timeout_s: float = 30.0,
        on_tick: Callable[[SimRunner], None] | None = None,
    ) -> ServerStats:
        """Serve ``n_ticks`` ticks (or until ``stop``); returns the counters.

        ``require`` names services whose liveliness tokens must be seen before tick 0;
        ``on_tick`` is called after each tick (progress bars, probes).
        """
        stop = stop or threading.Event()
        missing = self.wait_for_services(require, require_timeout_s, stop) if require else []
        if stop.is_set():
            return self.stats  # stopped while waiting: no tick served, no error
        if missing:
            raise SimError(f"services not alive after {require_timeout_s} s: {missing}")
        r = self.runner
        t0 = time.perf_counter()
        if self.lockstep:
            for _ in range(n_ticks):
                if stop.is_set():
                    break
                r.tick(self._controller)
                if on_tick is not None:
                    on_tick(r)
        else:
            self.timing = r.run_realtime(n_ticks, self._controller, stop=stop, on_tick=on_tick)
        self.stats.wall_s = time.perf_counter() - t0
        return self.stats

    # ------------------------------------------------------------------ per tick
    def _controller(self, runner: SimRunner) -> None:
        t = runner.time_s
        stamp = round(t * NS_PER_S)
        if self.probe is not None:
            self.probe(stamp)
        self.measurements.publish(runner, self.stats.ticks, stamp)
        if self.after_publish is not None:
            self.after_publish()
        dt = runner.world.dt_s
        self._take_holds()
        self._apply(self._jf, runner.mtm, t, t, "MTM servo_jf", effort=True)
        # The PSM setpoint may lag one tick (its PID tracks it anyway): the slave then
        # computes while the world steps, instead of on the lockstep's critical path.
        t_jp = t - self.psm_command_delay_ticks * dt
        self._apply(self._jp, runner.psm, t, t_jp, "PSM servo_jp", effort=False)
        self.stats.ticks += 1

    def _apply(
        self, cmd: _Command, arm: object, t: float, t_wanted: float, what: str, effort: bool
    ) -> None:
        """Apply the command stamped ``t_wanted`` (lockstep: wait for it) at tick time ``t``."""
        if not (self.lockstep and self.wait_for_commands):
            msg = cmd.inbox.poll()
        elif t_wanted < 0.0:
            msg = None  # nothing due yet; an early sample waits for its own tick (in order)
        else:
            msg = cmd.inbox.wait_stamp(t_wanted - 1e-7, self.command_timeout_s)
            if msg is None:
                self.stats.lockstep_timeouts += 1
                self.stats.last_error = f"{what}: no command for t = {t:.3f} s"
        decode_rejected = self._jf.inbox.rejected + self._jp.inbox.rejected
        self.stats.rejected_commands = decode_rejected + self._device_rejected
        if t_wanted < 0.0 and msg is None:
            return  # first tick of a delayed stream: the arm keeps its initial setpoint
        stamp = -float("inf") if msg is None else crtk_stamp_s(msg)
        if msg is not None and stamp > t + FUTURE_TOLERANCE_S:
            # A command answers a measurement this simulator published, stamped with its
            # tick time: one stamped after this tick answers nothing yet (another run's
            # clock, a glitch). Never applied, and it must not mask fresh commands by
            # moving last_t ahead (a lead below the watchdog's once did: review finding).
            self._device_rejected += 1
            self.stats.last_error = f"{what}: stamp {stamp:.3f} s is in the future"
            msg = None
            cmd.inbox.value = None
        if msg is None or t - stamp > self.watchdog_s:
            self._hold(cmd, arm)
            return
        if stamp > cmd.last_t:  # else handled already; the arm keeps what it has
            cmd.last_t = stamp
            values = np.asarray(msg.effort if effort else msg.position)
            names = msg.names or None
            try:
                command = arm.servo_jf if effort else arm.servo_jp  # type: ignore[attr-defined]
                sent = command(values, names)
                cmd.applied_t, cmd.holding = stamp, False
                if sent.clamped:
                    self.stats.clamped_commands += 1
            except SimError as exc:
                self._device_rejected += 1
                self.stats.rejected_commands += 1
                self.stats.last_error = f"{what}: {exc}"
        # The watchdog ages the last command applied: a stream of commands the arm
        # refuses (wrong size, names, range) kept it from ever holding, the MTM on its
        # last valid torque for as long as they came (review finding).
        if t - cmd.applied_t > self.watchdog_s:
            self._hold(cmd, arm)

    def _take_holds(self) -> None:
        """Apply each CRTK hold that came since the last tick: the arm holds, and only a
        command stamped after the last one applied moves it again (as after the
        simulator's own watchdog). Not in a lockstep run that waits for its commands:
        there a stalled producer stalls the simulator (its own wait covers it), and a
        hold sent on wall-clock timing, taken at whichever tick it arrived, made the run
        depend on that timing (review finding); such holds are counted, not applied."""
        deterministic = self.lockstep and self.wait_for_commands
        for i, (inbox, cmd, arm) in enumerate(self._holds):
            if inbox.poll() is None or inbox.received_mono_s <= self._holds_seen_s[i]:
                continue
            self._holds_seen_s[i] = inbox.received_mono_s
            if deterministic:
                self.stats.crtk_holds_ignored += 1
                continue
            self.stats.crtk_holds += 1
            cmd.holding = True
            arm.hold()

    def _hold(self, cmd: _Command, arm: object) -> None:
        """Watchdog: no fresh command: the arm holds its setpoint (an effort-controlled
        arm: where it was when the watchdog fired) until commands come again.

        Once, when the hold begins: repeating a setpoint every tick would make it a 1 kHz
        stream, and the first fresh command after it a velocity step of (command − hold)
        per millisecond, a motor kick at saturation.
        """
        self.stats.watchdog_holds += 1
        if not cmd.holding:
            cmd.holding = True
            arm.hold()  # type: ignore[attr-defined]

    def wait_for_services(
        self, services: Sequence[str], timeout_s: float, stop: threading.Event | None = None
    ) -> list[str]:
        """Block until the liveliness tokens of ``services`` are seen (or ``stop`` is
        set); return the missing."""
        deadline = time.monotonic() + timeout_s
        missing = list(services)
        while missing and time.monotonic() < deadline:
            if stop is not None and stop.is_set():
                break
            seen = live_services(self.node.session, self.keys, within_s=0.0)  # one query
            missing = [s for s in services if s not in seen]
            if missing:
                time.sleep(0.01)  # poll interval of a start-up wait, not synchronisation
        return missing
