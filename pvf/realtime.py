"""Real-time scheduling for a 1 kHz process: SCHED_FIFO at a chosen priority.

The dVRK runs its 1 kHz loops at a real-time priority, above everything that is not;
so can every ``pvf`` service (``--rt-priority``). Applied to every thread of the process
before it opens its Zenoh session, so the session's threads (started later) inherit it.
Measured on this 2-core VM (bench/loop_latency.py, real time, five processes): the
simulator's period jitter p99 fell from ~960 µs to ~200 µs and its deadline misses from
~50 % to ~5 %; the latency between the loops did not move (the cores stay saturated).

Priorities: 1 (lowest) to 99, as ``chrt``; above the kernel's own threaded interrupts (50)
only with care. Needs CAP_SYS_NICE (root) or an ``rtprio`` limit (``ulimit -r``).
"""

from __future__ import annotations

import contextlib
import os
import threading

MIN_PRIORITY, MAX_PRIORITY = 1, 99


class RealtimeError(RuntimeError):
    """The real-time priority could not be set (range, permission, platform)."""


def set_realtime_priority(priority: int) -> None:
    """Run every thread of this process, and every thread it starts afterwards, under
    SCHED_FIFO at ``priority`` (in [1, 99]).

    Raises:
        RealtimeError: ``priority`` is out of range, the platform has no SCHED_FIFO, or the
            process may not use it; the message says which and what to do.
    """
    if not MIN_PRIORITY <= priority <= MAX_PRIORITY:
        raise RealtimeError(
            f"real-time priority {priority!r} is out of range; valid: "
            f"{MIN_PRIORITY} to {MAX_PRIORITY}"
        )
    if not hasattr(os, "sched_setscheduler"):
        raise RealtimeError("this platform has no SCHED_FIFO; run without --rt-priority")
    param = os.sched_param(priority)
    try:
        # The calling thread first (later threads inherit from it), then any already
        # running (a BLAS pool started at import): on Linux a thread id names one thread.
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
        for tid in _other_threads():
            with contextlib.suppress(ProcessLookupError):  # it ended meanwhile
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
    except PermissionError:
        raise RealtimeError(
            f"SCHED_FIFO priority {priority} is not permitted: it needs CAP_SYS_NICE (root; "
            f"in a container, --cap-add SYS_NICE and a real-time CPU budget) or an rtprio "
            f"limit of at least {priority} (ulimit -r); run without --rt-priority otherwise"
        ) from None


def _other_threads() -> list[int]:
    """Thread ids of this process but the calling thread's (Linux; elsewhere none)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []
    me = threading.get_native_id()
    return [t for t in tids if t != me]
