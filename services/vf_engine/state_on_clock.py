"""Which slave or trocar state the VF engine uses at a master time: the newest, unless it is
off the master's clock while the one before it is still fresh.

One state out of its stream (stamped ahead, replayed, late) zeroed the fixture for a VF
tick, and the fade-in then took 0.43 s to come back (fault campaign finding). The states
come at the engine's own rate, so the one before is at most a period older.
"""

from __future__ import annotations

from typing import Generic, TypeVar

from pvf.inbox import Inbox
from pvf.messages import SlaveState, TrocarState
from pvf.node import is_fresh

S = TypeVar("S", SlaveState, TrocarState)


def state_stamp_s(state: SlaveState | TrocarState) -> float:
    """The time a state's values are from, in [s] (a trocar state's are as old as the raw
    sample they come from)."""
    sample_t_s = getattr(state, "sample_t_s", None)
    return state.t_s if sample_t_s is None else float(sample_t_s)


class OnClock(Generic[S]):
    """The state of one input stream to use at each VF tick.

    Args:
        timeout_s: A state this far from the master's time, either way, is not fresh,
            in [s] (the engine's input timeout).
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.last: S | None = None  # the newest state that was fresh when it came
        self._refused: S | None = None  # the newest one refused (counted once)

    def pick(self, inbox: Inbox[S], new: S | None, t_s: float) -> S | None:
        """The state to use at the master's time ``t_s`` [s], given the inbox's newest
        ``new``; a refused one is counted as rejected by ``inbox``, once.

        A fresh state stamped before the one in use (delivered late, out of order) is
        refused too: a "following" sent before a "clutched" would otherwise stand for it."""
        if new is None:
            return None
        last = self.last
        last_fresh = last is not None and is_fresh(t_s, state_stamp_s(last), self.timeout_s)
        fresh = is_fresh(t_s, state_stamp_s(new), self.timeout_s)
        older = last is not None and last_fresh and state_stamp_s(new) < state_stamp_s(last)
        if fresh and not older:
            self.last = new
            return new
        if last is None or not last_fresh:
            return new  # nothing fresh to fall back on: stale, as it is
        if self._refused is not new:
            self._refused = new
            why = "is off the master's clock" if not fresh else "is older than the state in use"
            inbox.reject(
                f"stamp {state_stamp_s(new):.6f} s {why} ({t_s:.6f} s); the state before it stands"
            )
        return last
