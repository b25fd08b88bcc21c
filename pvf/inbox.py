"""An inbox: the newest valid sample of one topic, decoded on the control thread.

Samples land in a channel (:mod:`pvf.channels`) from the Zenoh callback; the control loop
decodes them here, never inside the callback. Every inbox validates what it decodes and
counts what it rejects, so a malformed or non-finite sample never reaches a core.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from pvf.channels import FifoChannel, LatestSample
from pvf.polled_channel import PolledChannel
from pvf.stamp_gate import StampGate

T = TypeVar("T")
# Orders rejections across every inbox of the process (the newest has the highest number):
# the newest reason among a node's inboxes is then read off, not tracked by its reader.
_REJECTIONS = itertools.count(1)
Decoder = Callable[[bytes], T]
# An event in force stamped up to this far past the tick [s] (a console stamping its
# pedals a little after the arm's sample) is still on the tick's clock.
ORDER_SLACK_S = 0.1
# Events of two publishers (the console, `pvf pedal` on another host) whose clocks differ
# by up to this [s] are taken in the order they come: refused for being stamped before the
# one in force, a console's press after a `pvf pedal` release from a host 80 ms ahead was
# lost, the PSM following through the whole clutch hold (review finding).
ORDER_SKEW_S = 0.1


@dataclass
class Inbox(Generic[T]):
    """Newest valid sample of one topic, decoded on the control thread.

    Attributes:
        key: Key expression subscribed to.
        decoder: Bytes → value; raises ``ValueError`` (or a subclass) on bad input.
        value: Newest valid value, or ``None`` before the first.
        received_mono_s: ``time.monotonic()`` when ``value`` arrived, in [s].
        rejected: Samples that failed to decode, or that their reader refused (:meth:`reject`).
        last_error: Message of the newest rejection.
        rejected_order: When that was, among every inbox's rejections (0: never).
    """

    key: str
    decoder: Decoder[T]
    stamp_s: Callable[[T], float] | None = None  # sample time of a value, in [s]
    channel: LatestSample | FifoChannel | PolledChannel = field(default_factory=LatestSample)
    value: T | None = None
    pending: tuple[T, int] | None = None  # FIFO: decoded, due after the last poll_through
    received_mono_s: float = -float("inf")
    rejected: int = 0
    last_error: str = ""
    rejected_order: int = 0
    _through_s: float | None = field(default=None, init=False, repr=False)  # last tick [s]
    # Stamps of the events taken last [s] (duplicates are refused).
    _applied: deque[float] = field(default_factory=lambda: deque(maxlen=16), init=False, repr=False)

    def poll(self) -> T | None:
        """Decode the newest pending sample, if any; return the newest valid value."""
        raw = self.channel.take()
        if raw is not None:
            self._accept(raw.payload, raw.received_ns)
        return self.value

    def wait(
        self,
        predicate: Callable[[T], bool],
        timeout_s: float,
        refuse: Callable[[T], str] | None = None,
    ) -> T | None:
        """Wait up to ``timeout_s`` [s] for a valid value satisfying ``predicate``.

        A FIFO inbox consumes in order: if its value already satisfies ``predicate`` it
        takes nothing more, so later samples stay queued for a later wait (a lockstep
        consumer gets exactly the sample it asks for, however far ahead the producer is).
        A latest-only inbox first takes the newest sample. A sample taken for which
        ``refuse`` gives a reason (not ``""``) is counted as rejected with it and never
        becomes the value (e.g. one stamped far ahead of what the consumer waits for).
        """
        channel = self.channel
        value = self.value
        if value is not None and channel.in_order and predicate(value):
            return value
        deadline = -1.0
        while True:
            # Whatever is queued first, without looking at the clock: with a zero timeout
            # (the one-thread lockstep) a FIFO still reaches a sample queued behind others.
            raw = channel.take()
            while raw is not None:
                self._accept(raw.payload, raw.received_ns, refuse)
                value = self.value
                if value is not None and predicate(value):
                    return value
                raw = channel.take()
            value = self.value
            if value is not None and predicate(value):
                return value
            now = time.monotonic()
            if deadline < 0.0:
                deadline = now + timeout_s
            if now >= deadline:
                return None
            raw = channel.wait_take(deadline - now)
            if raw is not None:
                self._accept(raw.payload, raw.received_ns, refuse)
                value = self.value
                if value is not None and predicate(value):
                    return value

    def wait_stamp(self, at_least_s: float, timeout_s: float) -> T | None:
        """Wait for a value stamped at or after ``at_least_s`` [s] (needs ``stamp_s``)."""
        stamp = self._stamps()
        return self.wait(lambda v: stamp(v) >= at_least_s, timeout_s)

    def wait_window(self, from_s: float, to_s: float, timeout_s: float) -> T | None:
        """Wait for a value stamped in [``from_s``, ``to_s``] [s] (needs ``stamp_s``). A
        sample taken meanwhile that is stamped after ``to_s`` is counted as rejected and
        never becomes the value: in a lockstep wait, taken as the tick's sample, one
        stamped ahead of its stream answered every later wait (already "at or after")
        while the stream's own samples queued behind it."""
        stamp = self._stamps()

        def refuse(v: T) -> str:
            at = stamp(v)
            return (
                "" if at <= to_s else f"stamp {at:.6f} s ran ahead of the one due ({from_s:.6f} s)"
            )

        return self.wait(lambda v: from_s <= stamp(v) <= to_s, timeout_s, refuse)

    def wait_next(self, gate: StampGate, timeout_s: float) -> T | None:
        """Wait up to ``timeout_s`` [s] for a value ``gate`` still has to decide on (newer
        than the last it served, or a restarted clock; needs ``stamp_s``)."""
        stamp = self._stamps()
        return self.wait(lambda v: gate.wants(stamp(v)), timeout_s)

    def _stamps(self) -> Callable[[T], float]:
        if self.stamp_s is None:
            raise TypeError(f"inbox {self.key!r} has no stamp function")
        return self.stamp_s

    def poll_through(
        self,
        t_s: float,
        same_clock_s: float,
        replay_s: float | None = None,
        latch: Callable[[T], bool] | None = None,
    ) -> T | None:
        """Take, in order, every queued sample stamped at or before ``t_s`` [s]; return the
        value in force at this tick: the newest taken (or the previous one), unless
        ``latch`` says one taken now must be seen (below).

        For event streams (pedals, operating states), stamped on the loop's clock:
        - In lockstep the producer may run a few ticks ahead, and an event stamped after
          this tick must wait for its own tick, or whether it is seen would depend on
          scheduling. A sample stamped more than ``same_clock_s`` [s] after ``t_s`` cannot
          come from this clock (e.g. an operator stamping wall-clock time against a
          simulated clock) and is taken at once (``same_clock_s`` = 0: every queued
          sample is taken now).
        - An old event replayed is refused and counted: one stamped more than
          ``replay_s`` [s] before the tick this inbox was last polled through (a replayed
          "released" let the PSM follow while the clutch was held; an old "DISABLED"
          stopped the master: fault and fuzz findings). Measured from the last tick, not
          this one: after a gap in the loop's stream, an event sent during the gap is
          late, not old (measured from this tick, a press held through a 1 s gap was
          refused, and the PSM followed while the clutch was held: review finding).
          ``replay_s`` None: ``same_clock_s`` if > 0, else no bound.
        - So is one stamped more than ORDER_SKEW_S before the event in force (two
          publishers' clocks may differ by that), if that one is on this tick's clock
          (stamped no later than ``t_s`` + ORDER_SLACK_S; a restarted clock's events are
          then judged by the bound above alone): a reordered or replayed "released"
          overrode a newer "pressed" (review finding). Not without a replay
          bound: the stamps then come from clocks this one says nothing of.
        - Events taken in one tick collapse to the newest, unless one of them satisfies
          ``latch`` (e.g. a press, a loss of presence, a not-ready state) and the newest
          does not: that one is in force for this tick, the newest from the next. A
          press and release in one tick (a stalled loop) then still clutches, and the
          teleoperation anchors again (review finding: read as released, the PSM
          followed the repositioning).
        Needs a FIFO channel and ``stamp_s``.
        """
        if replay_s is None:
            replay_s = same_clock_s if same_clock_s > 0.0 else math.inf
        stamp = self.stamp_s
        if stamp is None or not self.channel.in_order:
            raise TypeError(f"inbox {self.key!r}: poll_through needs a FIFO channel and stamps")
        ref_s = t_s if self._through_s is None else min(t_s, self._through_s)
        if self._through_s is not None and t_s < self._through_s:
            self._applied.clear()  # the loop's clock went back: stamps of the old one
        self._through_s = t_s
        ordered = replay_s < math.inf  # (no bound: stamps of other clocks, unordered)
        latched: T | None = None
        while True:
            if self.pending is None:
                raw = self.channel.take()
                if raw is None:
                    break
                value = self._decode(raw.payload)
                if value is None:
                    continue
                self.pending = (value, raw.received_ns)
            value, received_ns = self.pending
            at = stamp(value)
            if t_s < at <= t_s + same_clock_s:
                break  # its tick has not come yet: it stays pending
            self.pending = None
            if at < ref_s - replay_s:
                self.reject(f"event stamped {at:.6f} s is older than the last tick ({ref_s:.6f} s)")
                continue
            held = self.value
            if ordered and held is not None:
                at_held = stamp(held)
                if at < at_held - ORDER_SKEW_S and at_held <= t_s + ORDER_SLACK_S:
                    self.reject(
                        f"event stamped {at:.6f} s is older than the one in force ({at_held:.6f} s)"
                    )
                    continue
            if ordered and at in self._applied:
                # The same event again (a bridge delivering it twice): within the skew
                # allowed above, a late duplicate of a "released" overrode a newer
                # "pressed" (review finding).
                self.reject(f"event stamped {at:.6f} s was already taken")
                continue
            self._applied.append(at)
            self.value = value
            self.received_mono_s = received_ns * 1e-9
            if latch is not None and latch(value):
                latched = value
        value = self.value
        if latched is not None and value is not None and not latch(value):  # type: ignore[misc]
            return latched
        return value

    def clear(self) -> None:
        """Forget the value and drop what is queued, undecoded (a clock restart: what
        was sent on the old clock means nothing on the new one)."""
        while self.channel.take() is not None:
            pass
        self.value, self.pending, self._through_s = None, None, None
        self._applied.clear()
        self.received_mono_s = -float("inf")

    @property
    def dropped(self) -> int:
        """In-order samples lost unread (a full queue dropped its oldest)."""
        return self.channel.dropped

    def age_s(self, now_mono_s: float | None = None) -> float:
        """Seconds since the newest valid value arrived (inf before the first)."""
        now = time.monotonic() if now_mono_s is None else now_mono_s
        return now - self.received_mono_s

    def _accept(
        self, payload: bytes, received_ns: int, refuse: Callable[[T], str] | None = None
    ) -> None:
        value = self._decode(payload)
        if value is None:
            return
        if refuse is not None:
            reason = refuse(value)
            if reason:
                self.reject(reason)
                return
        self.value = value
        self.received_mono_s = received_ns * 1e-9

    def reject(self, reason: str) -> None:
        """Count a sample its reader rejected after decoding it (e.g. by its stamp)."""
        self.rejected += 1
        self.last_error = reason
        self.rejected_order = next(_REJECTIONS)

    def _decode(self, payload: bytes) -> T | None:
        """The decoded sample, or ``None`` (counted) if it is invalid."""
        try:
            value = self.decoder(payload)
        except ValueError as exc:
            self.reject(str(exc))
            return None
        return value
