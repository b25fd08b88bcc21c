"""Hand-offs from a Zenoh subscriber callback to a control thread (SPEC §8).

Callbacks run on Zenoh's thread (or, in process, on the publisher's); they must never
block or call Zenoh, so a callback only copies the bytes out and stores them:

- :class:`LatestSample`: a ring channel of one, for control streams where only the newest
  sample matters;
- :class:`FifoChannel`: every sample in order (bounded), for streams a filter must see
  whole, or that a lockstep consumer must take one by one.

Each channel has one consumer (the control thread). Waking it goes through a plain lock
used as a binary semaphore rather than ``threading.Condition``: a condition allocates a
lock and manages a waiter list in Python on every wait, which at a few hand-offs per
1 kHz tick and per service was a measurable share of a lockstep tick. A wake-up may be
stale (the sample was already taken); consumers always re-check, so it costs one loop.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import zenoh


class ReceivedSample(NamedTuple):
    """What a callback keeps of a zenoh sample (plain bytes, no zenoh objects). A named
    tuple: immutable, and built several times per 1 kHz tick, faster than a dataclass."""

    key_expr: str
    payload: bytes
    attachment: bytes | None
    received_ns: int  # time.monotonic_ns() in the callback


def received(sample: zenoh.Sample) -> ReceivedSample:
    """Copy a sample out of zenoh (in the callback: zenoh reuses its buffers)."""
    att = sample.attachment
    return ReceivedSample(
        str(sample.key_expr),
        sample.payload.to_bytes(),
        None if att is None else att.to_bytes(),
        time.monotonic_ns(),
    )


class _Signal:
    """Wakes the one consumer; ``set`` never blocks and may be called from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._lock.acquire()  # held = nothing signalled

    def set(self) -> None:
        # try/except rather than contextlib.suppress: this runs for every sample received.
        try:  # noqa: SIM105
            self._lock.release()
        except RuntimeError:
            pass  # already signalled and not yet consumed

    def wait_for(
        self, take: Callable[[], ReceivedSample | None], timeout_s: float
    ) -> ReceivedSample | None:
        """``take()`` once it gives a sample, waiting up to ``timeout_s`` [s] for signals."""
        item = take()
        if item is not None or timeout_s <= 0.0:
            return item
        deadline = time.monotonic() + timeout_s
        while True:
            self._lock.acquire(timeout=max(deadline - time.monotonic(), 0.0))
            item = take()
            if item is not None or time.monotonic() >= deadline:
                return item


class LatestSample:
    """A ring channel of one: the callback overwrites, the control thread takes the newest.

    ``put`` holds a lock only for a reference swap and two counter updates, so the zenoh
    callback thread never waits on the control thread's work.
    """

    in_order = False

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._signal = _Signal()
        self._item: ReceivedSample | None = None
        self._received = 0
        self._overwritten = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Subscriber callback: copy the sample out of zenoh and keep it as the latest."""
        self.put(received(sample))

    def put(self, item: ReceivedSample) -> None:
        with self._lock:
            if self._item is not None:
                self._overwritten += 1
            self._item = item
            self._received += 1
        self._signal.set()

    def take(self) -> ReceivedSample | None:
        """The newest sample not yet taken, or ``None``; never waits for the network."""
        with self._lock:
            item, self._item = self._item, None
        return item

    def wait_take(self, timeout_s: float) -> ReceivedSample | None:
        """Like :meth:`take`, but wait up to ``timeout_s`` [s] for a sample (lockstep use)."""
        return self._signal.wait_for(self.take, timeout_s)

    @property
    def received(self) -> int:
        """Samples handed to :meth:`put` so far."""
        return self._received

    @property
    def overwritten(self) -> int:
        """Samples replaced before anyone took them (dropped as stale)."""
        return self._overwritten

    @property
    def dropped(self) -> int:
        """Samples lost: none. Only the newest is wanted here; an overwritten one was
        stale (see :attr:`overwritten`)."""
        return 0


class FifoChannel:
    """Every sample in order (bounded): for streams a filter must see whole, unlike the
    control streams where only the newest matters (:class:`LatestSample`)."""

    in_order = True

    def __init__(self, capacity: int = 4096) -> None:
        self._lock = threading.Lock()
        self._signal = _Signal()
        self._items: deque[ReceivedSample] = deque()
        self._capacity = capacity
        self.received = 0
        self.overwritten = 0  # dropped oldest when full

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Subscriber callback: copy the sample out of zenoh and queue it."""
        self.put(received(sample))

    def put(self, item: ReceivedSample) -> None:
        with self._lock:
            if len(self._items) >= self._capacity:
                self._items.popleft()
                self.overwritten += 1
            self._items.append(item)
            self.received += 1
        self._signal.set()

    def take(self) -> ReceivedSample | None:
        """The oldest sample not yet taken, or ``None``."""
        with self._lock:
            return self._items.popleft() if self._items else None

    def __len__(self) -> int:
        """Samples queued."""
        return len(self._items)

    @property
    def dropped(self) -> int:
        """Samples lost unread: the oldest, dropped when the queue was full."""
        return self.overwritten

    def wait_take(self, timeout_s: float) -> ReceivedSample | None:
        """The oldest sample not yet taken, waiting up to ``timeout_s`` [s] for one."""
        return self._signal.wait_for(self.take, timeout_s)
