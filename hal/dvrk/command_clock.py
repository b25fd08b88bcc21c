"""Which commands of a stream are live, by their stamps and arrival times (pure, no I/O).

A robot-side watch is re-armed by live commands only. A command answers a measurement of
the arm, so its stamp is on the arm's clock, and that clock advances at most as fast as
the commands arrive, plus a tolerance: ``0 < stamp − ref ≤ (arrival − ref's arrival) +
tolerance_s``, ``ref`` being the last live command. Whatever does not follow so is held
as a candidate, and taken only if the next command follows *it* (a restarted clock, or a
real jump). So:

- one payload replayed over and over never follows itself (the same stamp);
- two old payloads replayed in turn never follow each other (10 s apart in stamps,
  microseconds in arrival): re-arming on "newer, or far behind" let them keep a watch
  armed (review finding);
- one command glitched ahead is a candidate the next live command does not follow: the
  reference stays on the arm's clock (taken, it made every later command look old and
  tripped a hold with commands flowing, and an operating state stamped on the arm's
  clock looked like a replay: review findings);
- a check that comes late (a GC pause) sees a stamp far after the reference, but just as
  far in arrival time: live.

A stream restarted on a clock that went back is live again from its second command, but
such a restart (a candidate at or behind the reference) is confirmed at most once per
``restart_every_s`` of arrival time: two old commands 1 ms apart replayed in turn follow
each other, and confirmed each time, kept a stopped arm's watch armed (review finding).
A candidate ahead of the reference (a jump) is always confirmed, so a live stream takes
the clock back after a false restart.
"""

from __future__ import annotations

import math
from typing import Final

# How far a command's stamp may run ahead of the time it took to arrive since the last
# live one, in [s]: the jitter of the arm's and the bridge's publishing, and a simulator
# running faster than real time over one check of the watch.
TOLERANCE_S: Final = 0.1
RESTART_EVERY_S: Final = 1.0  # least arrival time between two restarts confirmed [s]


class CommandClock:
    """The live commands of one stream.

    Attributes:
        ref_s: Stamp of the newest live command, in [s] (-inf before the first).
        restarts: Times a clock that went back was confirmed.
    """

    def __init__(
        self, tolerance_s: float = TOLERANCE_S, restart_every_s: float = RESTART_EVERY_S
    ) -> None:
        if not 0.0 < tolerance_s < math.inf:
            raise ValueError(f"CommandClock: tolerance_s {tolerance_s!r}; valid: (0, inf) [s]")
        self.tolerance_s, self.restart_every_s = tolerance_s, restart_every_s
        self.ref_s = -math.inf
        self.restarts = 0
        self._ref_arrival_s = -math.inf
        self._candidate: tuple[float, float] | None = None
        self._restarted_at_s = -math.inf  # arrival of the last restart confirmed [s]

    def offer(self, stamp_s: float, arrival_s: float) -> bool:
        """Whether the command stamped ``stamp_s`` [s] on the arm's clock, arrived at
        ``arrival_s`` [s] (monotonic), is live; the caller offers each command once."""
        if self.ref_s == -math.inf or self._follows(
            stamp_s, arrival_s, self.ref_s, self._ref_arrival_s
        ):
            self._take(stamp_s, arrival_s)
            return True
        candidate = self._candidate
        if candidate is not None and self._follows(stamp_s, arrival_s, *candidate):
            back = stamp_s <= self.ref_s
            if not back or arrival_s - self._restarted_at_s >= self.restart_every_s:
                if back:
                    self.restarts += 1
                    self._restarted_at_s = arrival_s
                self._take(stamp_s, arrival_s)
                return True
        self._candidate = (stamp_s, arrival_s)
        return False

    def _follows(
        self, stamp_s: float, arrival_s: float, ref_s: float, ref_arrival_s: float
    ) -> bool:
        return 0.0 < stamp_s - ref_s <= (arrival_s - ref_arrival_s) + self.tolerance_s

    def _take(self, stamp_s: float, arrival_s: float) -> None:
        self.ref_s, self._ref_arrival_s, self._candidate = stamp_s, arrival_s, None
