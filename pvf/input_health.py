"""What a service's inboxes rejected and lost, for its state message and ``pvf status``.

Every inbox counts the samples it rejects (malformed, non-finite, out of range) and the
in-order samples its queue dropped unread; a service reports their sums at each state it
publishes, with the newest rejection's reason, so that an operator sees bad input where
it lands instead of only its effect (a stream that reads as stale).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from pvf.inbox import Inbox
from pvf.messages import MAX_ERROR_CHARS


class InputHealth(NamedTuple):
    """Attributes:
    rejected: Samples the inboxes rejected so far.
    dropped: In-order samples lost unread (a full queue dropped its oldest).
    last_error: ``"<key>: <reason>"`` of the newest rejection, or "" before any.
    """

    rejected: int = 0
    dropped: int = 0
    last_error: str = ""


class InputHealthMeter:
    """Sums a node's inbox counts; the newest rejection is the inbox whose count rose
    since the last :meth:`read` (the last of them in declaration order, if several)."""

    def __init__(self, inboxes: Sequence[Inbox[Any]]):
        self._inboxes = inboxes  # the node's own list: inboxes declared later count too
        self._seen: dict[int, int] = {}  # id(inbox) → rejected at the last read
        self._last_error = ""

    def read(self) -> InputHealth:
        rejected = dropped = 0
        for box in self._inboxes:
            n = box.rejected
            rejected += n
            dropped += box.dropped
            if n != self._seen.get(id(box), 0):
                self._seen[id(box)] = n
                self._last_error = f"{box.key}: {box.last_error}"[:MAX_ERROR_CHARS]
        return InputHealth(rejected, dropped, self._last_error)
