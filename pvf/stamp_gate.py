"""Which sample of a periodic stream a loop serves next, by its stamp (pure, no I/O).

A loop driven by a stream (the master and slave by their arm's joint states at 1 kHz, the
VF engine by the master's state at 200 Hz) serves each sample once, in stamp order: it
waits for one stamped after the last it served. Two kinds of stamp break that rule:

- a clock that went back (a simulator reset, a robot's clock set back): more than
  ``restart_gap_s`` behind the last served. Held until the next sample tells: one that
  follows it within the lead confirms the restart (served as one: waiting for "newer
  than the last" would stop the loop for good); one that follows the last served shows
  it was an old sample replayed (dropped, counted as an outlier). Samples behind by less
  than the gap (duplicates, late ones) are not wanted: passed over, uncounted.
- one sample stamped ahead of its stream (a glitch, a replay, a second publisher): had it
  been served, every valid sample after it would look old, and the loop would be silent
  for the whole lead (its arm's watchdog holds it), counting nothing. So a sample stamped
  more than the lead after the last served is held back, unserved, until the next
  sample tells: stamped within the lead of the last served, it shows the held one was
  an outlier (dropped, counted) and is served; otherwise the stream did jump (a gap, a
  clock stepped forward) and it is served, the held one passed over (a real gap thus
  costs the first sample after it, once). The lead is ``max_lead_s`` or
  :data:`LEAD_PERIODS` of the stream's own period (the median of the steps between its
  last served samples), whichever is longer, so that a stream slower than the lead is
  served sample by sample once its period is learnt (a fixed lead held every other
  sample of an 80 Hz stream back: review finding). Not
  recognised: two outliers in a row (the second is served as a jump; the loop is then
  silent until the stream catches up, or until it is ``restart_gap_s`` behind), and an
  outlier among a stream's first samples, while its period is still being learnt.

The trocar sensor's core keeps its own version of this rule, with its filter state
(``services/trocar_sensor/core.py``).
"""

from __future__ import annotations

import math
from collections import deque
from enum import Enum
from typing import Final

_STAMP_RESOLUTION_S = 1e-9  # stamps are integer [ns]: a lead of exactly max_lead_s is served
# A stamp this far behind the last one served is a clock that restarted (a simulator
# reset, a robot's clock set back) or an old sample replayed; the next sample tells
# (trocar_sensor/config.py's restart_gap_s, for the same reason).
CLOCK_RESTART_GAP_S: Final = 0.5
# A sample stamped further than this past the last one served waits for the next sample
# to tell whether it is out of its stream: ten 1 kHz joint-state periods (a shorter lead
# silences a loop for less than its arm's 30 ms watchdog), five periods of a 200 Hz state.
JOINT_STATE_MAX_LEAD_S: Final = 0.01
STATE_MAX_LEAD_S: Final = 0.025
LEAD_PERIODS: Final = 4  # a step this many of the stream's periods long is still served
PERIOD_STEPS: Final = 8  # the stream's period: the median of this many last steps


class Admission(Enum):
    """What a loop does with a sample its gate was offered."""

    SERVE = "serve"  # the stream's next sample
    SERVE_AFTER_OUTLIER = "serve_after_outlier"  # the next one; the one held was an outlier
    JUMP = "jump"  # ahead again after a sample held ahead: the stream did jump (a gap)
    RESTART = "restart"  # a restarted clock: serve it, reset what belongs to the old one
    HOLD = "hold"  # stamped too far ahead, or far behind: the next sample tells


class StampGate:
    """The stamp rule of one stream (see the module docstring).

    Args:
        max_lead_s: Largest step from the last served stamp a sample is served at once,
            in [s] (> 0; a few periods of the stream).
        restart_gap_s: A sample this far behind the last served is a restarted clock,
            in [s] (> ``max_lead_s``).
    """

    def __init__(self, max_lead_s: float, restart_gap_s: float) -> None:
        if not 0.0 < max_lead_s < restart_gap_s:
            raise ValueError(
                f"StampGate: max_lead_s {max_lead_s!r} and restart_gap_s {restart_gap_s!r}; "
                "valid: 0 < max_lead_s < restart_gap_s"
            )
        self.max_lead_s, self.restart_gap_s = max_lead_s, restart_gap_s
        self.last_s = -math.inf  # the last stamp served, in [s]
        self.held_s: float | None = None  # a stamp held back, in [s]
        self.outliers = 0  # samples held, then shown to be out of the stream (ahead, old)
        self.outlier_s: float | None = None  # the newest of them, in [s]
        self.restarts = 0
        self._steps: deque[float] = deque(maxlen=PERIOD_STEPS)  # between served stamps [s]

    def period_s(self) -> float:
        """The stream's period as learnt from its served samples (the lower median of
        their last steps), in [s]; 0 before two samples were served."""
        steps = sorted(self._steps)
        return steps[(len(steps) - 1) // 2] if steps else 0.0

    def lead_s(self) -> float:
        """The largest step past the last served stamp served at once, in [s]."""
        return max(self.max_lead_s, LEAD_PERIODS * self.period_s())

    def wants(self, stamp_s: float) -> bool:
        """Whether a sample stamped ``stamp_s`` [s] is still to be decided: not the one
        held, and newer than the last served or a restarted clock (an inbox predicate)."""
        if stamp_s == self.held_s:
            return False
        return stamp_s > self.last_s or stamp_s < self.last_s - self.restart_gap_s

    def admit(self, stamp_s: float) -> Admission:
        """Decide on a sample stamped ``stamp_s`` [s] that :meth:`wants` accepted."""
        held, self.held_s = self.held_s, None
        last = self.last_s
        if last == -math.inf:
            self.last_s = stamp_s  # the first: nothing to judge it by
            return Admission.SERVE
        if stamp_s < last:  # beyond the restart gap behind (wants() passed it)
            if held is not None and held < last and 0.0 < stamp_s - held <= self.lead_s():
                self.restarts += 1  # the sample held behind was the new clock's first
                self.last_s = stamp_s
                return Admission.RESTART
            # A restart, or an old sample replayed: the next sample tells. (Served at
            # once, a replayed PSM state was taken as a restart, and the PSM commanded to
            # its 2 s old joints: review finding.)
            self.held_s = stamp_s
            return Admission.HOLD
        step = stamp_s - last
        # (The median only when the fixed lead is passed: rare for a stream faster.)
        if step <= self.max_lead_s + _STAMP_RESOLUTION_S or step <= self.lead_s():
            self._served(stamp_s, step)
            if held is not None:
                self.outliers += 1
                self.outlier_s = held
                return Admission.SERVE_AFTER_OUTLIER
            return Admission.SERVE
        if held is not None and held > last:
            self._served(stamp_s, step)  # ahead again after a sample held ahead: a jump
            return Admission.JUMP
        self.held_s = stamp_s
        return Admission.HOLD

    def _served(self, stamp_s: float, step_s: float) -> None:
        # The period is learnt from served samples only: learnt from every sample
        # offered, an interleaved second stream stamped ahead taught a longer period
        # until it was served and the real one passed over (review finding).
        self._steps.append(step_s)
        self.last_s = stamp_s

    @property
    def outlier_reason(self) -> str:
        """An inbox's rejection reason for the outlier just dropped."""
        return (
            f"stamp {self.outlier_s:.6f} s was out of its stream (the next: "
            f"{self.last_s:.6f} s); dropped"
        )


def stream_gate(max_lead_s: float) -> StampGate:
    """The stamp rule of a loop's driving stream (a restart beyond CLOCK_RESTART_GAP_S)."""
    return StampGate(max_lead_s, CLOCK_RESTART_GAP_S)
