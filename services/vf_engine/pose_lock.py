"""When pose mode may render its line: only once the line sits on the surgeon's own work.

A line that is still travelling towards the pose fit (SPEC §3.4) pulls the tool off the
path the surgeon is drawing, and the points recorded meanwhile are biased towards the
line they are meant to correct. The tank would also have to pay for dragging a stiff
spring along. So pose mode keeps the stiffness at zero until the tracked line has
converged on a fit whose points span enough of the line, and drops it again if the fit
jumps away (hysteresis between the two gaps). Lowering the stiffness is always passive.

The lock also waits for a back-and-forth: the fitted points must have come back on
themselves along the line by a retrace length (``pose_lock_retrace_m``, 0 to skip, see
:func:`retrace_m`), i.e. the stroke has turned back. A fit of a first, partial stroke
cannot tell the line the surgeon follows from a slow lateral drift of the hand over that
stroke: the drift shows up as a tilt, extrapolated ahead of the tool. Once the stroke has
been completed and retraced, the points at one place along the line come from two times,
and a drift no longer fits as a tilt. An engaging line then fades in (engagement.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def lateral_gap_m(
    point_m: Sequence[float], origin_m: Sequence[float], R: Sequence[float], free_normal: bool
) -> float:
    """Constrained distance in [m] of ``point_m`` (3,) from the line (``origin_m`` (3,),
    ``R`` row-major (9,)).

    All in the slave frame; the line runs along column 1 of R. With ``free_normal`` only
    the lateral axis (column 0) counts; the surface normal (column 2) is free. Plain
    floats: this runs at every pose-mode tick (see candidate.py).
    """
    r0, r1, r2 = point_m[0] - origin_m[0], point_m[1] - origin_m[1], point_m[2] - origin_m[2]
    if free_normal:
        return abs(R[0] * r0 + R[3] * r1 + R[6] * r2)
    d0, d1, d2 = R[1], R[4], R[7]
    u = d0 * r0 + d1 * r1 + d2 * r2
    o0, o1, o2 = r0 - u * d0, r1 - u * d1, r2 - u * d2
    return math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)


def point_on_line_near(
    x_m: Sequence[float], origin_m: Sequence[float], R: Sequence[float]
) -> tuple[float, float, float]:
    """Foot of the perpendicular from ``x_m`` (3,) on the infinite line through
    ``origin_m`` (3,) along column 1 of ``R`` (row-major (9,)), slave frame, [m]."""
    d0, d1, d2 = R[1], R[4], R[7]
    o0, o1, o2 = origin_m[0], origin_m[1], origin_m[2]
    u = d0 * (x_m[0] - o0) + d1 * (x_m[1] - o1) + d2 * (x_m[2] - o2)
    return o0 + u * d0, o1 + u * d1, o2 + u * d2


def retrace_m(along_m: np.ndarray) -> float:
    """How far (N,) positions along a line [m], in order, came back on themselves.

    The smaller of the largest fall below the running maximum and the largest rise above
    the running minimum: a stroke forward then back by r gives r; a one-way stroke gives
    0 however it jitters along the line (only a jitter's own amplitude), and lateral
    wiggles or the descent onto the tissue do not move ``along`` at all.
    """
    if along_m.size < 2:
        return 0.0
    fall = float((np.maximum.accumulate(along_m) - along_m).max())
    rise = float((along_m - np.minimum.accumulate(along_m)).max())
    return min(fall, rise)


@dataclass
class PoseLock:
    """Hysteresis on the gap between the tracked line and its pose fit.

    Attributes:
        on_m: Gap below which the line engages, in [m] (slave frame).
        off_m: Gap above which it releases, in [m]; above ``on_m``.
        span_m: Extent along the line the fitted points must cover to engage, in [m].
        retrace_m: How far the fitted points must have come back on themselves along the
            line to engage, in [m] (:func:`retrace_m`): the stroke has turned back.
        locked: Whether the line may be rendered now.
    """

    on_m: float
    off_m: float
    span_m: float
    retrace_m: float = 0.0
    locked: bool = False

    def update(self, gap_m: float, points_span_m: float, points_retrace_m: float = 0.0) -> bool:
        """Follow the gap (and the fit's extent and retrace) of this tick; return
        :attr:`locked`."""
        if (
            gap_m < self.on_m
            and points_span_m >= self.span_m
            and points_retrace_m >= self.retrace_m
        ):
            self.locked = True
        elif gap_m > self.off_m:
            self.locked = False
        return self.locked

    def release(self) -> None:
        """Forget the lock (a new region, a new fixture)."""
        self.locked = False
