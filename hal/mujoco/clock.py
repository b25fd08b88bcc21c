"""Clocks of the simulator: lockstep (simulated time) and real time (1 kHz wall clock).

Lockstep: now_s = tick · dt_s, advanced only by the simulator, so runs are deterministic and
as fast as the computer allows. Real time: periods on `time.perf_counter`, waited for by a
hybrid wait — `time.sleep` until `spin_s` before the deadline (the OS wakes late by tens of
µs), then a busy spin — recording the wake-up lateness (jitter) and the deadline misses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np


class LockstepClock:
    """Simulated time of a lockstep run: now_s = tick · dt_s (dt_s in [s])."""

    def __init__(self, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s = {dt_s!r} must be a finite period > 0 [s]")
        self.dt_s = dt_s
        self.tick = 0

    def now_s(self) -> float:
        return self.tick * self.dt_s

    def advance(self, n: int = 1) -> None:
        self.tick += n

    def reset(self) -> None:
        self.tick = 0


@dataclass(frozen=True)
class TimingStats:
    """Real-time loop timing: lateness of each wake-up after its deadline, in [s].

    Attributes:
        periods: number of periods waited.
        jitter_p50_s, jitter_p99_s, jitter_max_s: lateness percentiles and maximum.
        deadline_misses: periods whose deadline had already passed when waiting began
            (the loop body overran), each skipped period counted.
    """

    periods: int
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    deadline_misses: int

    @property
    def miss_ratio(self) -> float:
        return self.deadline_misses / max(self.periods, 1)


class RealTimeClock:
    """Fixed-period wall clock: call `start()`, then `wait_next()` once per period."""

    def __init__(self, period_s: float = 0.001, spin_s: float = 2e-4, capacity: int = 1 << 16):
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s = {period_s!r} must be a finite period > 0 [s]")
        if not 0.0 <= spin_s <= period_s:
            raise ValueError(f"spin_s = {spin_s!r} must be in [0, period_s = {period_s}] [s]")
        self.period_s = period_s
        self.spin_s = spin_s
        self._lateness = np.zeros(max(capacity, 1))
        self._count = 0
        self._misses = 0
        self._t0 = time.perf_counter()
        self._deadline = self._t0

    def start(self) -> None:
        """Time 0 is now; the first deadline is one period from now."""
        self._t0 = time.perf_counter()
        self._deadline = self._t0 + self.period_s
        self._count = 0
        self._misses = 0

    def now_s(self) -> float:
        return time.perf_counter() - self._t0

    def wait_next(self) -> float:
        """Wait for the next period's deadline; returns the wake-up lateness in [s]."""
        deadline = self._deadline
        now = time.perf_counter()
        if now > deadline:
            # Overran: count every deadline already gone and keep the period grid.
            missed = int((now - deadline) / self.period_s) + 1
            self._misses += missed
            deadline += (missed - 1) * self.period_s
            lateness = now - deadline
        else:
            remaining = deadline - now
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)
            while (now := time.perf_counter()) < deadline:
                pass
            lateness = now - deadline
        self._record(lateness)
        self._deadline = deadline + self.period_s
        return lateness

    def _record(self, lateness: float) -> None:
        if self._count == self._lateness.size:
            self._lateness = np.concatenate([self._lateness, np.zeros(self._lateness.size)])
        self._lateness[self._count] = lateness
        self._count += 1

    def stats(self) -> TimingStats:
        late = self._lateness[: self._count]
        if late.size == 0:
            return TimingStats(0, 0.0, 0.0, 0.0, self._misses)
        p50, p99 = np.percentile(late, [50.0, 99.0])
        return TimingStats(self._count, float(p50), float(p99), float(late.max()), self._misses)
