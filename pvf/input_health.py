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


def input_health(inboxes: Sequence[Inbox[Any]]) -> InputHealth:
    """What ``inboxes`` rejected and lost so far, and the newest rejection's reason (read
    off the inboxes: any number of readers see the same)."""
    rejected = dropped = 0
    newest: Inbox[Any] | None = None
    for box in inboxes:
        rejected += box.rejected
        dropped += box.dropped
        if box.rejected_order and (newest is None or box.rejected_order > newest.rejected_order):
            newest = box
    last = "" if newest is None else f"{newest.key}: {newest.last_error}"[:MAX_ERROR_CHARS]
    return InputHealth(rejected, dropped, last)
