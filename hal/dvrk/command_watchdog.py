"""When to stop an arm whose command stream has stopped (pure, no I/O; the robot's side).

The dVRK keeps applying the last ``servo_jf`` or ``servo_jp`` it was given: its 30 ms
watchdog is its I/O's, between the PC and the controller boards, not one on the command
streams. A master that crashed, or a link between hosts that was cut, would leave its last
torque on the MTM, fixture force included, with no meter accounting for it. So a watch
runs next to the robot (the bridge's host) for each arm. Once its command stream has been
live, it trips when the stream stops for longer than ``timeout_s``, or when the service
producing it loses its liveliness token, whichever comes first; a trip asks the arm to
hold (CRTK ``hold``), once. Any newer valid command re-arms it, whatever the token says:
kept disarmed until the token came back, a watch tripped by a token that went while a
stream still flowed was blind to that stream stopping (review finding). A token that goes
trips the watch once per time it goes.

An arm that says it is not ready (not ENABLED, not homed, or busy: homing, moving on its
own) takes no servo commands, and its commander stops on purpose (the slave does): the
watch stands down, since a hold would abort the arm's own motion (the dVRK's ``hold``
stops an active trajectory: review finding). Commands after it is ready again re-arm it.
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
        self.arm_ready: bool | None = None  # None: the arm's state never heard
        self.armed = False  # commands came since the last trip (or the start)
        self._gone_tripped = False  # the token's going has tripped the watch already
        self.trips = 0
        self.last_trip = Trip.NONE

    def command(self, arrived_s: float) -> None:
        """A valid command arrived at ``arrived_s`` [s] (a monotonic clock). One not
        newer than the last (the same sample read again) changes nothing: it must not
        re-arm a watch that tripped on it."""
        if arrived_s <= self.last_command_s:
            return
        self.last_command_s = arrived_s
        if self.arm_ready is not False:
            self.armed = True

    def producer(self, alive: bool) -> None:
        """The producing service's liveliness token appeared (True) or went (False)."""
        if alive:
            self._gone_tripped = False
        elif not self.armed:
            # Gone while the arm is held already or takes no commands: nothing to trip
            # now, and carried over it tripped a hold on the first command after
            # re-arming, commands flowing (review finding).
            self._gone_tripped = True
        self.producer_alive = alive

    def arm_state(self, ready: bool) -> None:
        """The arm said whether it takes servo commands (ENABLED, homed, not busy)."""
        self.arm_ready = ready
        if not ready:
            self.armed = False  # stand down: its commander stops on purpose

    def check(self, now_s: float) -> Trip:
        """Whether to hold the arm now (once per trip), at ``now_s`` [s]."""
        if not self.armed:
            return Trip.NONE
        if self.producer_alive is False and not self._gone_tripped:
            self._gone_tripped = True
            reason = Trip.PRODUCER_GONE
        elif now_s - self.last_command_s > self.timeout_s:
            reason = Trip.STALE
        else:
            return Trip.NONE
        self.armed = False
        self.trips += 1
        self.last_trip = reason
        return reason
