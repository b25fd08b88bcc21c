"""An inbox: the newest valid sample of one topic, decoded on the control thread.

Samples land in a channel (:mod:`pvf.channels`) from the Zenoh callback; the control loop
decodes them here, never inside the callback. Every inbox validates what it decodes and
counts what it rejects, so a malformed or non-finite sample never reaches a core.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from pvf.channels import FifoChannel, LatestSample

T = TypeVar("T")
Decoder = Callable[[bytes], T]


@dataclass
class Inbox(Generic[T]):
    """Newest valid sample of one topic, decoded on the control thread.

    Attributes:
        key: Key expression subscribed to.
        decoder: Bytes → value; raises ``ValueError`` (or a subclass) on bad input.
        value: Newest valid value, or ``None`` before the first.
        received_mono_s: ``time.monotonic()`` when ``value`` arrived, in [s].
        rejected: Samples that failed to decode.
        last_error: Message of the newest rejection.
    """

    key: str
    decoder: Decoder[T]
    stamp_s: Callable[[T], float] | None = None  # sample time of a value, in [s]
    channel: LatestSample | FifoChannel = field(default_factory=LatestSample)
    value: T | None = None
    received_mono_s: float = -float("inf")
    rejected: int = 0
    accepted: int = 0
    last_error: str = ""

    def poll(self) -> T | None:
        """Decode the newest pending sample, if any; return the newest valid value."""
        raw = self.channel.take()
        if raw is not None:
            self._accept(raw.payload, raw.received_ns)
        return self.value

    def wait(self, predicate: Callable[[T], bool], timeout_s: float) -> T | None:
        """Wait up to ``timeout_s`` [s] for a valid value satisfying ``predicate``.

        A FIFO inbox consumes in order: if its value already satisfies ``predicate`` it
        takes nothing more, so later samples stay queued for a later wait (a lockstep
        consumer gets exactly the sample it asks for, however far ahead the producer is).
        A latest-only inbox first takes the newest sample.
        """
        value = self.value
        if value is not None and isinstance(self.channel, FifoChannel) and predicate(value):
            return value
        deadline = time.monotonic() + timeout_s
        self.poll()
        while self.value is None or not predicate(self.value):
            left = deadline - time.monotonic()
            if left <= 0.0:
                return None
            raw = self.channel.wait_take(left)
            if raw is not None:
                self._accept(raw.payload, raw.received_ns)
        return self.value

    def wait_stamp(self, at_least_s: float, timeout_s: float) -> T | None:
        """Wait for a value stamped at or after ``at_least_s`` [s] (needs ``stamp_s``)."""
        stamp = self.stamp_s
        if stamp is None:
            raise TypeError(f"inbox {self.key!r} has no stamp function")
        return self.wait(lambda v: stamp(v) >= at_least_s, timeout_s)

    def wait_newer(self, than_s: float, timeout_s: float) -> T | None:
        """Wait for a value stamped strictly after ``than_s`` [s] (needs ``stamp_s``)."""
        stamp = self.stamp_s
        if stamp is None:
            raise TypeError(f"inbox {self.key!r} has no stamp function")
        return self.wait(lambda v: stamp(v) > than_s, timeout_s)

    def age_s(self, now_mono_s: float | None = None) -> float:
        """Seconds since the newest valid value arrived (inf before the first)."""
        now = time.monotonic() if now_mono_s is None else now_mono_s
        return now - self.received_mono_s

    def _accept(self, payload: bytes, received_ns: int) -> None:
        try:
            value = self.decoder(payload)
        except ValueError as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return
        self.value = value
        self.accepted += 1
        self.received_mono_s = received_ns * 1e-9
