"""The robot-side command watchdog as a service: ``pvf watchdog``, next to the robot.

It watches the MTM's ``servo_jf`` (from the master) and the PSM's ``servo_jp`` (from the
slave): their arrival, their producers' liveliness tokens, and each arm's CRTK operating
state (an arm that takes no commands is not held). When a watch trips
(:mod:`hal.dvrk.command_watchdog`) it sends that arm a CRTK ``hold``. Run it on the host
of the robot (or of the bridge to it), so that a cut link between hosts trips it too; in
simulation the simulator takes the hold as the dVRK would.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field

from hal.crtk.codec import JointStateData, decode_joint_state, decode_operating_state
from hal.crtk.command_codec import encode_hold
from hal.crtk.data import OperatingStateData, takes_commands
from hal.dvrk.command_clock import CommandClock
from hal.dvrk.command_watchdog import CommandWatch, Trip
from hal.models.description import ArmDescription, load_arm
from pvf.inbox import Inbox
from pvf.node import EVENT_REPLAY_S, Node, crtk_stamp_s

CommandField = Literal["effort", "position"]  # what a command stream carries

SERVICE = "watchdog"
_log = logging.getLogger("pvf.watchdog")


class WatchdogConfig(BaseModel):
    """Robot-side watchdog parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    timeout_s: float = Field(
        0.03, gt=0.0, le=1.0, description="longest gap between commands before a hold [s]"
    )
    period_s: float = Field(
        0.002, gt=0.0, le=0.1, description="how often the streams are checked [s]"
    )
    follow_arm_state: bool = Field(
        True,
        description="stand down while an arm's operating state says it takes no commands "
        "(False: ignore the state, as for a slave with require_arm_ready: false)",
    )


def command_decoder(desc: ArmDescription, field: CommandField) -> Callable[[bytes], JointStateData]:
    """A decoder of the commands ``desc``'s arm can use: ``field`` with one value per
    joint, and the arm's joint names (or the console's, or none). Only such a command
    re-arms a watch: re-armed on arrival alone, a command with no effort, another arm's,
    or one of the wrong size kept the watch from holding an arm on its last torque (fuzz
    finding)."""
    n, names, console = desc.n_joints, tuple(desc.joint_names), desc.console_joint_names

    def decode(payload: bytes) -> JointStateData:
        js = decode_joint_state(payload)
        values = js.effort if field == "effort" else js.position
        if values.shape != (n,):
            raise ValueError(f"command needs {n} {field} values, got {values.shape[0]}")
        if js.names and js.names != names and js.names != console:
            raise ValueError(f"command joint names {list(js.names)[:8]}; expected {list(names)}")
        return js

    return decode


@dataclass
class _Watched:
    """One arm's command stream, its producer, its operating state and its hold
    publisher."""

    arm: str
    producer: str
    inbox: Inbox[JointStateData]
    state: Inbox[OperatingStateData]
    hold: zenoh.Publisher
    watch: CommandWatch
    # Only live commands re-arm the watch (hal.dvrk.command_clock): replays, glitches
    # ahead, and a late check's jump are told apart by stamps and arrival times.
    clock: CommandClock = field(default_factory=CommandClock)
    cmd_offered: JointStateData | None = None  # the newest command offered to the clock
    state_taken: OperatingStateData | None = None  # the newest state judged
    state_refused: OperatingStateData | None = None  # refused as old: judged again after
    # a restarted clock is confirmed (it may be the new clock's, heard first) ...
    state_refused_arrival_s: float = -math.inf  # ... by when it arrived [s] (monotonic)


def of_the_new_clock(
    state: OperatingStateData, arrived_s: float, clock_s: float, clock_arrival_s: float
) -> bool:
    """Whether a state refused as old, arrived at ``arrived_s`` [s] (monotonic), is to be
    taken now that a restarted clock stands at ``clock_s`` [s] by a command arrived at
    ``clock_arrival_s`` [s]: one that lets the arm be commanded (a replayed pair of
    commands confirming a "restart" revived a refused "DISABLED", the watch stood down for
    good), stamped where the new clock stood when it arrived, within EVENT_REPLAY_S (an
    old clock's "DISABLED", 95 s ahead of the new one, was taken; a fixed window about
    the clock's stamp refused an "ENABLED" heard 1.5 s before the new clock's first
    commands, and that watch never armed: review findings). Taken wrongly, such a state
    risks a hold too many, never one too few."""
    expected_s = clock_s - (clock_arrival_s - arrived_s)
    return takes_commands(state) and abs(crtk_stamp_s(state) - expected_s) <= EVENT_REPLAY_S


class WatchdogService:
    """The watchdog's loop body on an open node (see the module docstring)."""

    NAME = SERVICE

    def __init__(
        self,
        node: Node,
        config: WatchdogConfig | None = None,
        lockstep: bool = False,
        wait_s: float = 2.0,
    ) -> None:
        self.node = node
        self.cfg = cfg = config or WatchdogConfig()
        k = node.keys
        m, p = k.mtm, k.psm
        arms: tuple[tuple[str, str, CommandField, str, str, str, str], ...] = (
            ("MTM", "mtm", "effort", "master", m.servo_jf, m.operating_state, m.hold),
            ("PSM", "psm", "position", "slave", p.servo_jp, p.operating_state, p.hold),
        )
        self.watched = [
            _Watched(
                arm,
                producer,
                node.inbox(cmd, command_decoder(load_arm(model), field)),
                node.inbox(state, decode_operating_state),
                node.event_publisher(hold),
                CommandWatch(cfg.timeout_s),
            )
            for arm, model, field, producer, cmd, state, hold in arms
        ]
        self.holds_sent = 0
        self._tick = threading.Event()  # never set: the check period's wait
        # Tokens, forwarded from Zenoh's thread; the watches read them on this one.
        self._alive: dict[str, bool] = {}
        by_key = {k.alive(w.producer): w.producer for w in self.watched}

        def on_token(sample: zenoh.Sample) -> None:
            name = by_key.get(str(sample.key_expr))
            if name is not None:
                self._alive[name] = sample.kind == zenoh.SampleKind.PUT

        self._tokens = [
            node.session.liveliness().declare_subscriber(key, on_token, history=True)
            for key in by_key
        ]
        _log.info(
            "watching %s; hold after %.0f ms without a command, or when a producer goes%s",
            ", ".join(f"{w.arm} commands (from {w.producer})" for w in self.watched),
            cfg.timeout_s * 1e3,
            "" if cfg.follow_arm_state else " (the arms' states ignored)",
        )

    def step(self, wait_s: float) -> bool:
        """Wait one check period, then check every stream; True if a hold was sent."""
        self._tick.wait(min(wait_s, self.cfg.period_s))
        now = time.monotonic()
        sent = False
        for w in self.watched:
            if w.producer in self._alive:
                w.watch.producer(self._alive[w.producer])
            state = w.state.poll() if self.cfg.follow_arm_state else None
            if state is not None and state is not w.state_taken:
                w.state_taken = state
                self._take_state(w, state)
            cmd = w.inbox.poll()
            if cmd is not None and cmd is not w.cmd_offered:
                w.cmd_offered = cmd
                restarts = w.clock.restarts
                if w.clock.offer(crtk_stamp_s(cmd), w.inbox.received_mono_s):
                    refused, restarted = w.state_refused, w.clock.restarts != restarts
                    arrived, now_arrival = w.state_refused_arrival_s, w.inbox.received_mono_s
                    if (
                        restarted
                        and refused is not None
                        and of_the_new_clock(refused, arrived, w.clock.ref_s, now_arrival)
                    ):
                        self._take_state(w, refused, check_age=False)  # before: it may arm
                    w.watch.command(w.inbox.received_mono_s)
            trip = w.watch.check(now)
            if trip is not Trip.NONE:
                w.hold.put(encode_hold())
                self.holds_sent += 1
                sent = True
                gap_ms = (now - w.watch.last_command_s) * 1e3
                _log.warning(
                    "%s: %s (last command %.0f ms ago): hold sent", w.arm, trip.value, gap_ms
                )
        return sent

    def _take_state(self, w: _Watched, state: OperatingStateData, check_age: bool = True) -> None:
        """Follow a newly arrived operating state, unless it is stamped more than
        EVENT_REPLAY_S before the arm's own clock (its newest command's stamp): an old
        "DISABLED" replayed had stood the watch down, the arm on its last torque (fuzz
        finding)."""
        at, clock_s = crtk_stamp_s(state), w.clock.ref_s
        w.state_refused = None
        if check_age and at < clock_s - EVENT_REPLAY_S:
            w.state.reject(f"state stamped {at:.6f} s, the arm's clock at {clock_s:.6f} s")
            w.state_refused, w.state_refused_arrival_s = state, w.state.received_mono_s
            return
        ready = takes_commands(state)
        if w.watch.arm_ready is not False and not ready:
            _log.info("%s takes no commands (%s, busy %s): stands down", w.arm,
                      state.state, state.is_busy)  # fmt: skip
        w.watch.arm_state(ready)

    def on_stop(self) -> None:
        """Undeclare the token subscribers (the session closes with the node)."""
        for sub in self._tokens:
            sub.undeclare()
        self._tokens = []
