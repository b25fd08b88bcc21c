"""The thin Zenoh shell every service shares: session, typed inboxes, publishers, liveliness.

A service's node owns one :class:`Node`; its control loop takes decoded samples from
:class:`Inbox` es (never from inside a Zenoh callback) and publishes through typed helpers.
Every inbox validates what it decodes and counts what it rejects, so a malformed or
non-finite sample never reaches a core.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import zenoh

from hal.crtk.codec import JointStateData, decode_joint_state
from hal.lifecycle import Lifecycle
from pvf.keys import Keys
from pvf.zenoh_session import (
    LatestSample,
    ReceivedSample,
    ZenohSettings,
    build_config,
    declare_alive_token,
    declare_control_publisher,
    declare_data_publisher,
)

T = TypeVar("T")
Decoder = Callable[[bytes], T]


def crtk_stamp_s(value: object) -> float:
    """Sample time in [s] of a decoded CRTK message (its header stamp)."""
    return float(value.stamp_ns) * 1e-9  # type: ignore[attr-defined]


STATE_PERIOD_TICKS = 5  # master/slave/trocar states go out at the VF rate (200 Hz)
TICK_S = 0.001


def on_state_tick(t_s: float, period_ticks: int = STATE_PERIOD_TICKS) -> bool:
    """Whether a 1 kHz loop publishes its state at sample time ``t_s`` [s].

    The VF engine consumes these states at its own 200 Hz ticks and the master's port
    report carries running sums, so publishing every tick would only load the network.
    Keyed on the sample time, so every service agrees on which ticks they are.
    """
    return round(t_s / TICK_S) % period_ticks == 0


def joint_state_decoder(n_joints: int) -> Callable[[bytes], JointStateData]:
    """A CDR decoder of ``sensor_msgs/JointState`` that also requires ``n_joints``
    positions and velocities, so a wrong-sized sample is rejected and counted in the
    inbox rather than failing inside a core."""

    def decode(payload: bytes) -> JointStateData:
        js = decode_joint_state(payload)
        if js.position.shape != (n_joints,) or js.velocity.shape != (n_joints,):
            raise ValueError(
                f"JointState needs {n_joints} positions and velocities, got "
                f"{js.position.shape[0]} and {js.velocity.shape[0]}"
            )
        return js

    return decode


def msg_stamp_s(value: object) -> float:
    """Sample time in [s] of one of the project's own messages."""
    return float(value.t_s)  # type: ignore[attr-defined]


class FifoChannel:
    """Every sample in order (bounded): for streams a filter must see whole, unlike the
    control streams where only the newest matters (:class:`LatestSample`)."""

    def __init__(self, capacity: int = 4096) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._items: deque[ReceivedSample] = deque()
        self._capacity = capacity
        self.received = 0
        self.overwritten = 0  # dropped oldest when full

    def on_sample(self, sample: zenoh.Sample) -> None:
        att = sample.attachment
        item = ReceivedSample(
            str(sample.key_expr),
            sample.payload.to_bytes(),
            None if att is None else att.to_bytes(),
            time.monotonic_ns(),
        )
        with self._cond:
            if len(self._items) >= self._capacity:
                self._items.popleft()
                self.overwritten += 1
            self._items.append(item)
            self.received += 1
            self._cond.notify_all()

    def take(self) -> ReceivedSample | None:
        with self._cond:
            return self._items.popleft() if self._items else None

    def wait_take(self, timeout_s: float) -> ReceivedSample | None:
        with self._cond:
            self._cond.wait_for(lambda: bool(self._items), timeout=timeout_s)
            return self._items.popleft() if self._items else None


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
        """Wait up to ``timeout_s`` [s] for a valid value satisfying ``predicate``."""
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


class Node(Lifecycle):
    """One service's Zenoh session with its liveliness token; use as a context manager."""

    def __init__(self, service: str, settings: ZenohSettings, keys: Keys):
        self.service = service
        self.settings = settings
        self.keys = keys
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self.inboxes: list[Inbox[object]] = []

    @property
    def session(self) -> zenoh.Session:
        """The open session (raises if the node is not open)."""
        if self._session is None:
            raise RuntimeError(f"node {self.service!r} is not open; use it as a context manager")
        return self._session

    def connect(self) -> None:
        """Open the session (the service is not announced until :meth:`announce`)."""
        self._session = zenoh.open(build_config(self.settings))

    def announce(self) -> None:
        """Declare ``<ns>/pvf/alive/<service>``: call once every inbox is declared, so a
        peer that waits for the token knows this service will hear it."""
        if self._token is None:
            self._token = declare_alive_token(self.session, self.keys, self.service)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._session is None:
            return
        try:
            for sub in self._subscribers:
                sub.undeclare()
            if self._token is not None:
                self._token.undeclare()
        finally:
            self._subscribers.clear()
            self._token = None
            self._session.close()  # whatever failed above, the session is closed
            self._session = None

    def inbox(
        self,
        key: str,
        decoder: Decoder[T],
        stamp_s: Callable[[T], float] | None = None,
        fifo: bool = False,
    ) -> Inbox[T]:
        """Subscribe to ``key`` and return the inbox its samples land in.

        ``stamp_s`` gives a value's sample time in [s], for :meth:`Inbox.wait_stamp`;
        ``fifo`` keeps every sample in order instead of only the newest.
        """
        box: Inbox[T] = Inbox(key, decoder, stamp_s)
        if fifo:
            box.channel = FifoChannel()
        self._subscribers.append(self.session.declare_subscriber(key, box.channel.on_sample))
        self.inboxes.append(box)  # type: ignore[arg-type]
        return box

    def control_publisher(self, key: str, lockstep: bool = False) -> zenoh.Publisher:
        """Publisher for a command or measurement stream: REAL_TIME priority, express.

        Real time: drop on congestion (SPEC §8). Lockstep: block rather than drop, since a
        lost sample would stall the lockstep until its timeout. (Not express would save
        ~20 µs per put, but a batched sample can then wait for the next one to be flushed:
        seen here as rare 2 s lockstep stalls.)
        """
        if lockstep:
            return self.session.declare_publisher(
                key,
                priority=zenoh.Priority.REAL_TIME,
                express=False,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        return declare_control_publisher(self.session, key)

    def data_publisher(self, key: str) -> zenoh.Publisher:
        """Publisher for state and telemetry."""
        return declare_data_publisher(self.session, key)

    def rejected_total(self) -> int:
        """Samples rejected by every inbox of this node."""
        return sum(box.rejected for box in self.inboxes)
