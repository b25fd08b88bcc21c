"""A channel that Zenoh fills natively and the control thread polls: no Python callback.

For the one-thread lockstep (:mod:`pvf.cooperative`). There a Python callback per sample
(copy the bytes out, lock, store, signal) costs more than the sample's own journey
through Zenoh, and nobody waits on a signal anyway: every service steps after the tick's
samples were delivered. So the subscriber gets Zenoh's own ring buffer (one slot for a
latest-only stream, :data:`IN_ORDER_CAPACITY` for an in-order one: the oldest is dropped
when full, as :class:`pvf.channels.FifoChannel` does) and :meth:`PolledChannel.take`
pops from it. :meth:`PolledChannel.wait_take` never blocks: on that one thread no other
service could answer while it waited.
"""

from __future__ import annotations

import time
from typing import Final

import zenoh

from pvf.channels import ReceivedSample

IN_ORDER_CAPACITY: Final = 4096  # samples queued per in-order stream, as FifoChannel


class PolledChannel:
    """Zenoh's ring buffer behind a subscriber, read as a channel (one consumer).

    Args:
        in_order: Keep every sample in order (bounded) instead of only the newest.
    """

    def __init__(self, in_order: bool) -> None:
        self.in_order = in_order
        capacity = IN_ORDER_CAPACITY if in_order else 1
        self.handler: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(
            capacity
        )
        self._subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        self._key = ""
        self.received = 0  # samples taken
        # Zenoh's ring drops its oldest silently, uncounted. In the one-thread lockstep
        # every in-order stream is drained at each tick of its consumer, ~1 sample per
        # tick against IN_ORDER_CAPACITY, so it does not fill.
        self.dropped = 0

    def attach(self, subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]], key: str) -> None:
        """The subscriber declared with :attr:`handler`, and its key expression."""
        self._subscriber, self._key = subscriber, key

    def take(self) -> ReceivedSample | None:
        """The next sample (the newest, for a latest-only stream), or ``None``."""
        if self._subscriber is None:
            return None
        sample = self._subscriber.try_recv()
        if sample is None:
            return None
        self.received += 1
        return ReceivedSample(self._key, sample.payload.to_bytes(), None, time.monotonic_ns())

    def wait_take(self, timeout_s: float) -> ReceivedSample | None:
        """Like :meth:`take`: polled, it never waits (``timeout_s`` [s] is not used)."""
        return self.take()
