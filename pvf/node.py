"""The thin Zenoh shell every service shares: session, typed inboxes, publishers, liveliness.

A service's node owns one :class:`Node`; its control loop takes decoded samples from
:class:`Inbox` es (never from inside a Zenoh callback) and publishes through typed helpers.
Every inbox validates what it decodes and counts what it rejects, so a malformed or
non-finite sample never reaches a core.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, TypeVar

import zenoh

from hal.crtk.codec import JointStateData, decode_joint_state
from hal.lifecycle import Lifecycle
from hal.models.description import ArmDescription
from pvf.channels import FifoChannel, LatestSample

# Re-exported: the inbox lives in pvf.inbox; services import it from here with the Node.
from pvf.inbox import Decoder as Decoder
from pvf.inbox import Inbox as Inbox
from pvf.input_health import InputHealth, input_health
from pvf.keys import Keys
from pvf.polled_channel import PolledChannel
from pvf.zenoh_session import (
    ZenohSettings,
    build_config,
    declare_alive_token,
    declare_control_publisher,
    declare_data_publisher,
    declare_event_publisher,
)

T = TypeVar("T")


def crtk_stamp_s(value: object) -> float:
    """Sample time in [s] of a decoded CRTK message (its header stamp)."""
    return float(value.stamp_ns) * 1e-9  # type: ignore[attr-defined]


def is_fresh(now_s: float, stamp_s: float, timeout_s: float) -> bool:
    """Whether a sample stamped ``stamp_s`` may drive motion or force at ``now_s`` (both
    in [s]): no older than ``timeout_s``, and no further ahead either. A sample stamped
    in the future is on another clock (or replayed, or forged); trusting it would keep a
    dead stream "fresh" until the clock caught up with it. The master treats a fixture
    command the same way (services.master.core)."""
    age = now_s - stamp_s
    return -timeout_s <= age <= timeout_s


STATE_PERIOD_TICKS = 5  # master/slave/trocar states go out at the VF rate (200 Hz)
TICK_S = 0.001
# A pedal event stamped up to this far after a lockstep tick is the simulator running
# ahead (a few ticks at most; the engine reads pedals every 5 ms): it waits for its own
# tick (Inbox.poll_through). Anything stamped further ahead is on another clock (an
# operator's wall-clock stamp against the simulated one): applied now; anything stamped
# further behind is an old event replayed: refused, counted. (1 s let one event stamped
# 0.9 s ahead hold every later event back: fault campaign finding.)
PEDAL_SAME_CLOCK_S = 0.05


# Real time: an event (pedal, operating state) stamped this far before the arm's own
# sample is an old one replayed: refused, counted. The dVRK console stamps them on the
# arm's clock; `pvf pedal` stamps its own host's, which must then be kept within this of
# the robot's (chrony, PTP: as the real-dVRK setup requires for every stamp compared).
# None waits for its tick (a host's clock may run ahead).
EVENT_REPLAY_S = 1.0


class EventWindow(NamedTuple):
    """The ``same_clock_s`` and ``replay_s`` of :meth:`Inbox.poll_through`, in [s]."""

    same_clock_s: float
    replay_s: float


def event_window(lockstep: bool) -> EventWindow:
    """How event streams (pedals, operating states) are taken against a loop's clock.

    Lockstep: each event at the tick its stamp falls in, one older than its tick
    refused. Real time: every event as it arrives, one older than EVENT_REPLAY_S refused.
    """
    if lockstep:
        return EventWindow(PEDAL_SAME_CLOCK_S, PEDAL_SAME_CLOCK_S)
    return EventWindow(0.0, EVENT_REPLAY_S)


def on_state_tick(t_s: float, period_ticks: int = STATE_PERIOD_TICKS) -> bool:
    """Whether a 1 kHz loop publishes its state at sample time ``t_s`` [s].

    The VF engine consumes these states at its own 200 Hz ticks and the master's port
    report carries running sums, so publishing every tick would only load the network.
    Keyed on the sample time, so every service agrees on which ticks they are.
    """
    return round(t_s / TICK_S) % period_ticks == 0


MEASURED_LIMIT_MARGIN = 0.1  # of a joint's range: measured joints beyond it are a fault
# Measured joint speeds beyond this, in [rad/s] or [m/s], are a sensor fault: no hand moves
# a dVRK joint at a tenth of it, and a velocity of 1e160 (finite, so accepted before) had
# turned the master's dynamics into NaN.
MEASURED_SPEED_LIMIT = 100.0


def joint_state_decoder(
    n_joints: int, desc: ArmDescription | None = None, max_speed: float | None = None
) -> Callable[[bytes], JointStateData]:
    """A CDR decoder of ``sensor_msgs/JointState`` that also requires ``n_joints``
    positions and velocities, so a wrong-sized sample is rejected and counted in the
    inbox rather than failing inside a core.

    With ``max_speed`` (for a consumer that computes with the velocities: the master, see
    :data:`MEASURED_SPEED_LIMIT`), every |q̇| must lie within it. With ``desc``, measured
    positions must also lie within the arm's joint limits widened
    by :data:`MEASURED_LIMIT_MARGIN` of each range: a joint far outside them is an encoder
    or calibration fault, and teleoperating from it would drive the other arm towards an
    absurd target (the consumer then treats the stream as stale and holds).
    """
    bounds: list[tuple[str, float, float]] = []
    names = () if desc is None else tuple(desc.joint_names)
    console = None if desc is None else desc.console_joint_names
    if desc is not None:
        for name, lo, hi in zip(desc.joint_names, desc.qmin, desc.qmax, strict=True):
            pad = MEASURED_LIMIT_MARGIN * (float(hi) - float(lo))
            bounds.append((name, float(lo) - pad, float(hi) + pad))

    def decode(payload: bytes) -> JointStateData:
        js = decode_joint_state(payload)
        if js.position.shape != (n_joints,) or js.velocity.shape != (n_joints,):
            raise ValueError(
                f"JointState needs {n_joints} positions and velocities, got "
                f"{js.position.shape[0]} and {js.velocity.shape[0]}"
            )
        if names and js.names and js.names != names and js.names != console:
            # Positions are read by index: another arm's joints, or these in another
            # order, would be taken for this arm's (a message without names is by index).
            expected = list(names) if console is None else f"{list(names)} or {list(console)}"
            raise ValueError(f"JointState names {list(js.names)[:8]}; expected {expected}")
        if max_speed is not None:
            fastest = max(map(abs, js.velocity.tolist()), default=0.0)
            if fastest > max_speed:
                raise ValueError(
                    f"JointState velocity {fastest:.4g} is out of range; valid: "
                    f"|v| <= {max_speed:g} (a sensor fault beyond)"
                )
        if bounds:
            # Plain floats: this runs for every measured joint state at 1 kHz.
            for q, (name, lo, hi) in zip(js.position.tolist(), bounds, strict=True):
                if not lo <= q <= hi:
                    raise ValueError(
                        f"JointState position of {name} = {q:.4g} is out of range; "
                        f"valid: [{lo:.4g}, {hi:.4g}] (the joint limits and a margin)"
                    )
        return js

    return decode


def msg_stamp_s(value: object) -> float:
    """Sample time in [s] of one of the project's own messages."""
    return float(value.t_s)  # type: ignore[attr-defined]


class Node(Lifecycle):
    """One service's Zenoh session with its liveliness token; use as a context manager.

    With ``session`` the node borrows an open session
    instead of opening its own, as every service of the in-process system does: it then
    undeclares only what it declared and never closes the session. A borrowing node's
    subscriber callbacks run on the delivering thread (for an in-process publisher, the
    publisher's own thread) rather than on a Python thread per subscriber: they only copy
    bytes into a channel, and the extra thread would cost two GIL hand-offs per sample.
    With ``polled`` its inboxes read Zenoh's own queues instead, with no Python callback
    at all, and their waits never block (:mod:`pvf.polled_channel`: the one-thread
    lockstep only). With ``ordered`` (lockstep, on a session of its own) the callbacks also
    run on Zenoh's receiving thread, so the samples of one link land in the inboxes in the
    order they were sent, across subscribers: a pedal event the simulator sends before tick
    t's joint states is then in its inbox by the time they are. (Otherwise each subscriber
    hands off to a Python thread of its own, and that order is lost.)
    """

    def __init__(
        self,
        service: str,
        settings: ZenohSettings | None,
        keys: Keys,
        *,
        session: zenoh.Session | None = None,
        polled: bool = False,
        ordered: bool = False,
    ):
        self.service = service
        self.polled = polled
        self.ordered = ordered
        self.settings = settings
        self.keys = keys
        self._borrowed: zenoh.Session | None = session
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._publishers: list[zenoh.Publisher] = []
        self.inboxes: list[Inbox[object]] = []

    @property
    def borrowed(self) -> bool:
        """Whether the session belongs to someone else (not closed by :meth:`close`)."""
        return self._borrowed is not None

    @property
    def session(self) -> zenoh.Session:
        """The open session (raises if the node is not open)."""
        if self._session is None:
            raise RuntimeError(f"node {self.service!r} is not open; use it as a context manager")
        return self._session

    def connect(self) -> None:
        """Open the session, or take the borrowed one (the service is not announced until
        :meth:`announce`)."""
        if self._borrowed is not None:
            self._session = self._borrowed
        elif self.settings is None:
            raise TypeError(f"node {self.service!r}: give settings to open a session, or one")
        else:
            self._session = zenoh.open(build_config(self.settings))

    def announce(self) -> None:
        """Declare ``<ns>/pvf/alive/<service>``: call once every inbox is declared, so a
        peer that waits for the token knows this service will hear it."""
        if self._token is None:
            self._token = declare_alive_token(self.session, self.keys, self.service)

    def close(self) -> None:
        """Undeclare everything and close the session unless borrowed (idempotent)."""
        if self._session is None:
            return
        try:
            for sub in self._subscribers:
                sub.undeclare()
            for pub in self._publishers:
                pub.undeclare()
            if self._token is not None:
                self._token.undeclare()
        finally:
            self._subscribers.clear()
            self._publishers.clear()
            self._token = None
            if self._borrowed is None:
                self._session.close()  # whatever failed above, an owned session is closed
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
        if self.polled:
            polled = PolledChannel(in_order=fifo)
            subscriber = self.session.declare_subscriber(key, polled.handler)
            polled.attach(subscriber, key)
            box.channel = polled
            self._subscribers.append(subscriber)  # type: ignore[arg-type]
            self.inboxes.append(box)  # type: ignore[arg-type]
            return box
        channel = FifoChannel() if fifo else LatestSample()
        box.channel = channel
        on_sample = channel.on_sample
        direct = self.borrowed or self.ordered
        handler = zenoh.handlers.Callback(on_sample, indirect=False) if direct else on_sample
        self._subscribers.append(self.session.declare_subscriber(key, handler))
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
            pub = self.session.declare_publisher(
                key,
                priority=zenoh.Priority.REAL_TIME,
                express=False,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        else:
            pub = declare_control_publisher(self.session, key)
        self._publishers.append(pub)
        return pub

    def event_publisher(self, key: str, lockstep: bool = False) -> zenoh.Publisher:
        """Publisher for an event stream (pedals): REAL_TIME priority, and block rather
        than drop on congestion, in real time too. Events are sent once per change; a
        dropped clutch press would leave the slave following while the surgeon moves the
        MTM to reposition it. Lockstep: exactly a lockstep control publisher, so that the
        events keep their order with the measurements they are stamped with."""
        if lockstep:
            return self.control_publisher(key, lockstep=True)
        pub = declare_event_publisher(self.session, key)
        self._publishers.append(pub)
        return pub

    def data_publisher(self, key: str) -> zenoh.Publisher:
        """Publisher for state and telemetry."""
        pub = declare_data_publisher(self.session, key)
        self._publishers.append(pub)
        return pub

    def input_health(self) -> InputHealth:
        """What this node's inboxes rejected and lost so far, and the newest reason."""
        return input_health(self.inboxes)
