"""Keeping the in-process system's Python threads on one CPU.

The GIL runs one Python thread at a time, so the in-process system's threads (simulator
and services) never use more than one core together. Spread over two CPUs they only pay:
each of the several hand-offs per 1 kHz tick (a sample wakes a service; the GIL passes on)
then wakes a thread on the other CPU, and on this 2-vCPU VM such a wake-up (an
inter-processor interrupt, a VM exit) and the cache misses after it cost more than the
work handed over. Measured here (geometry-adaptation, 3000 lockstep ticks, medians of 4
pairs): 0.66× real time, 1600 µs CPU per tick spread over both CPUs; 1.44× and 690 µs on
one. Zenoh's own threads, started before, keep every CPU.

Several systems at once (the experiments run variants in parallel processes) take
different CPUs: each holds an advisory lock file per CPU it uses, released when it ends
(or dies), and the next takes a free one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

try:
    import fcntl
except ImportError:  # not POSIX: no affinity either
    fcntl = None  # type: ignore[assignment]


def current_cpu() -> int | None:
    """The CPU the calling thread runs on now (Linux), else None."""
    try:
        stat = Path("/proc/thread-self/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[36])  # field 39, "processor"


@contextmanager
def pinned(cpu: int | None) -> Iterator[None]:
    """Run the calling thread, and the threads it starts in the block, on ``cpu`` only.

    No-op for ``None`` or where affinity cannot be set; the previous affinity of the
    calling thread is restored on exit.
    """
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)  # 0: the calling thread on Linux
    os.sched_setaffinity(0, {cpu})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


@contextmanager
def one_free_cpu() -> Iterator[int | None]:
    """:func:`pinned` to a CPU no other system here holds, preferring the current one
    (the current one if all are held); yields it (None: no pinning possible)."""
    here = current_cpu()
    if here is None or fcntl is None or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    # Every CPU of the machine, not the caller's mask: the caller may be pinned already.
    others = [c for c in range(os.cpu_count() or 1) if c != here]
    with contextlib.ExitStack() as stack:
        cpu = here
        for candidate in [here, *others]:
            lock = _try_lock(candidate)
            if lock is None:
                continue
            stack.callback(lock.close)  # closing the file releases the lock
            try:
                stack.enter_context(pinned(candidate))
            except OSError:  # not a CPU this process may use
                stack.close()
                continue
            cpu = candidate
            break
        else:
            stack.enter_context(pinned(here))  # all held: share the current one
        yield cpu


def spare_cpus() -> set[int]:
    """CPUs for work that should not take the calling thread's: the machine's CPUs outside
    the calling thread's affinity if it is pinned to some of them, else every CPU. A
    cpuset may still forbid some of them: whoever applies the set must allow for that."""
    every = set(range(os.cpu_count() or 1))
    if not hasattr(os, "sched_getaffinity"):
        return every
    return (every - os.sched_getaffinity(0)) or every


def _try_lock(cpu: int) -> IO[str] | None:
    path = Path(tempfile.gettempdir()) / f"pvf-cpu-{cpu}.lock"
    try:
        f = path.open("a")
    except OSError:
        return None
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        return None
    return f
