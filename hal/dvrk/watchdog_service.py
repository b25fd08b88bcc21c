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
import threading
import time
from dataclasses import dataclass

import zenoh
from pydantic import BaseModel, ConfigDict, Field

from hal.crtk.codec import decode_joint_state, decode_operating_state
from hal.crtk.command_codec import encode_hold
from hal.crtk.data import OperatingStateData, takes_commands
from hal.dvrk.command_watchdog import CommandWatch, Trip
from pvf.inbox import Inbox
from pvf.node import Node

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


@dataclass
class _Watched:
    """One arm's command stream, its producer, its operating state and its hold
    publisher."""

    arm: str
    producer: str
    inbox: Inbox[object]
    state: Inbox[OperatingStateData]
    hold: zenoh.Publisher
    watch: CommandWatch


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
        self.watched = [
            _Watched(
                arm,
                producer,
                node.inbox(cmd, decode_joint_state),
                node.inbox(state, decode_operating_state),
                node.event_publisher(hold),
                CommandWatch(cfg.timeout_s),
            )
            for arm, producer, cmd, state, hold in (
                ("MTM", "master", k.mtm.servo_jf, k.mtm.operating_state, k.mtm.hold),
                ("PSM", "slave", k.psm.servo_jp, k.psm.operating_state, k.psm.hold),
            )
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
            if state is not None:
                ready = takes_commands(state)
                if w.watch.arm_ready is not False and not ready:
                    _log.info("%s takes no commands (%s, busy %s): stands down", w.arm,
                              state.state, state.is_busy)  # fmt: skip
                w.watch.arm_state(ready)
            if w.inbox.poll() is not None:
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

    def on_stop(self) -> None:
        """Undeclare the token subscribers (the session closes with the node)."""
        for sub in self._tokens:
            sub.undeclare()
        self._tokens = []
