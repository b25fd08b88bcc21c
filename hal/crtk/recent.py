"""Decoding from memory what this very process just encoded (the in-process system).

``decode(encode(m)) == m`` exactly: CDR carries float64 bit for bit, and an encoder only
produces payloads from inputs it has checked, which its decoder would accept. When every
service runs in one process (``pvf.system``'s shared session) each 1 kHz joint state is
encoded once and then parsed again by up to two services, and each parse costs more than
the whole control law of a service. Inside :func:`sharing`, encoders therefore remember
their last payloads with the value they stand for, and a decoder handed one of those very
bytes returns that value (immutable: read-only arrays in a named tuple, safe to share
between threads) instead of parsing them.

Anything else (bytes from another process, a test, garbage, or a payload that fell out of
the memory) is parsed and checked by rosbags as always, so no rejection rule changes.
Outside :func:`sharing` nothing is remembered: separate processes would never hit.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Generic, TypeVar

T = TypeVar("T")
CAPACITY = 64  # payloads remembered per message type (a few ticks of every stream)

_lock = threading.Lock()
_users = 0  # active sharing() blocks


def active() -> bool:
    """Whether encoders remember their payloads (some :func:`sharing` block is open)."""
    return _users > 0


@contextmanager
def sharing() -> Iterator[None]:
    """Remember encoded payloads while the block runs (nestable, any thread)."""
    global _users
    with _lock:
        _users += 1
    try:
        yield
    finally:
        with _lock:
            _users -= 1


class Recent(Generic[T]):
    """The last :data:`CAPACITY` payloads of one message type with their decoded values."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: dict[bytes, T] = {}

    def remember(self, payload: bytes, value: T) -> None:
        with self._lock:
            items = self._items
            if len(items) >= CAPACITY:
                del items[next(iter(items))]  # the oldest: dicts keep insertion order
            items[payload] = value

    def recall(self, payload: object) -> T | None:
        """The value of ``payload`` if it is one of the remembered bytes, else None."""
        if type(payload) is not bytes or not _users:
            return None
        with self._lock:
            return self._items.get(payload)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
