"""When to stop an arm whose command stream has stopped (pure, no I/O; the robot's side).

The dVRK keeps applying the last ``servo_jf`` or ``servo_jp`` it was given: its 30 ms
watchdog is its I/O's, between the PC and the controller boards, not one on the command
streams. A master that crashed, or a link between hosts that was cut, would leave its last
torque on the MTM, fixture force included, with no meter accounting for it. So a watch
runs next to the robot (the bridge's host) for each arm: once its command stream has been
live, it trips when the stream stops for longer than ``timeout_s``, or at once when the
service producing it loses its liveliness token, whichever comes first. A trip asks the
arm to hold (CRTK ``hold``), once. The watch re-arms on the next valid command from a
producer that is live (or was never seen: a producer without a token).
"""

from __future__ import annotations

import math
from enum import Enum


class Trip(Enum):
    """Why a watch tripped (NONE: it did not, this time)."""

    NONE = "none"
    STALE = "stale"  # no command for longer than the timeout
    PRODUCER_GONE = "producer_gone"  # the producing service's liveliness token went


class CommandWatch:
    """The watch of one arm's command stream.

    Args:
        timeout_s: Longest gap between two commands before the arm is held, in [s]
            (0 < timeout_s ≤ 1; a few periods of the stream: 30 ms for 1 kHz).
    """

    def __init__(self, timeout_s: float) -> None:
        if not 0.0 < timeout_s <= 1.0:
            raise ValueError(f"CommandWatch: timeout_s {timeout_s!r}; valid: (0, 1] [s]")
        self.timeout_s = timeout_s
        self.last_command_s = -math.inf  # arrival of the newest valid command [s]
        self.producer_alive: bool | None = None  # None: its token never seen
        self.armed = False  # commands came since the last trip (or the start)
        self.trips = 0

    def command(self, arrived_s: float) -> None:
        """A valid command arrived at ``arrived_s`` [s] (a monotonic clock). One not
        newer than the last (the same sample read again) changes nothing: it must not
        re-arm a watch that tripped on it."""
        if arrived_s <= self.last_command_s:
            return
        self.last_command_s = arrived_s
        if self.producer_alive is not False:
            self.armed = True  # (from a producer known gone, it stays tripped)

    def producer(self, alive: bool) -> None:
        """The producing service's liveliness token appeared (True) or went (False)."""
        self.producer_alive = alive

    def check(self, now_s: float) -> Trip:
        """Whether to hold the arm now (once per trip), at ``now_s`` [s]."""
        if not self.armed:
            return Trip.NONE
        if self.producer_alive is False:
            reason = Trip.PRODUCER_GONE
        elif now_s - self.last_command_s > self.timeout_s:
            reason = Trip.STALE
        else:
            return Trip.NONE
        self.armed = False
        self.trips += 1
        return reason
