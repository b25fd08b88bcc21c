"""Zenoh session plumbing shared by every node and the simulator (SPEC §8).

- :class:`ZenohSettings` (pydantic, frozen) → :func:`build_config` → ``zenoh.Config``;
  multicast scouting is off by default, endpoints are validated before zenoh sees them
  (zenoh accepts ``tcp/127.0.0.1:notaport`` silently).
- :func:`open_session` always closes the session: an open session with callback
  subscribers hangs interpreter exit.
- :class:`LatestSample` (from :mod:`pvf.channels`): a "ring channel of one" fed by a
  subscriber callback, read by the control thread (:func:`subscribe_latest`).
- Control publishers: ``Priority.REAL_TIME``, ``express=True`` (no batching) and
  ``CongestionControl.DROP`` (zenoh's default, stated explicitly: for a 1 kHz set-point a
  dropped stale sample is better than a blocked loop).
- Test helpers: :func:`free_loopback_port`, :func:`loopback_router`,
  :func:`loopback_client_settings`, :func:`wait_until`.

Topology: a router with clients is the simplest deterministic shape. A peer that does not
listen receives nothing from other peers, so peers must listen (validated).
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, FilePath, field_validator, model_validator

# Re-exported (their home is pvf.channels): callers import them from here too.
from pvf.channels import LatestSample as LatestSample
from pvf.channels import ReceivedSample as ReceivedSample
from pvf.keys import Keys

ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls")
_ENDPOINT = re.compile(
    r"(?P<proto>[a-z]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>\d+)"
)
_LOOPBACK_NAMES = ("localhost",)


class SessionError(RuntimeError):
    """A Zenoh session could not be opened (the message carries zenoh's reason)."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``<proto>/<host>:<port>`` locator."""

    protocol: str
    host: str  # without IPv6 brackets
    port: int

    @property
    def is_loopback(self) -> bool:
        if self.host in _LOOPBACK_NAMES:
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    @property
    def is_unspecified(self) -> bool:
        try:
            return ipaddress.ip_address(self.host).is_unspecified
        except ValueError:
            return False


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``tcp|udp|tls/<host>:<port>`` (IPv6 in brackets); raise ``ValueError`` if invalid."""
    m = _ENDPOINT.fullmatch(text) if isinstance(text, str) else None
    if m is None or m["proto"] not in ENDPOINT_PROTOCOLS:
        raise ValueError(
            f"endpoint {text!r} is invalid; valid: <{'|'.join(ENDPOINT_PROTOCOLS)}>/<host>:<port>, "
            "e.g. tcp/127.0.0.1:7447 or tcp/[::1]:7447 (no metadata, no config suffix)"
        )
    host, port = m["host"].strip("[]"), int(m["port"])
    if m["host"].startswith("["):
        try:
            ipaddress.IPv6Address(host)
        except ValueError as exc:
            raise ValueError(f"endpoint {text!r}: {host!r} is not an IPv6 address") from exc
    if port > 65535:
        raise ValueError(f"endpoint {text!r}: port {port} out of range; valid: 0..65535")
    return Endpoint(m["proto"], host, port)


class TlsSettings(BaseModel):
    """TLS / mutual TLS for multi-host deployments (``transport/link/tls`` in zenoh)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    root_ca_certificate: FilePath
    listen_certificate: FilePath | None = None
    listen_private_key: FilePath | None = None
    connect_certificate: FilePath | None = None
    connect_private_key: FilePath | None = None
    enable_mtls: bool = True
    verify_name_on_connect: bool = True


class ZenohSettings(BaseModel):
    """Typed session configuration; :func:`build_config` turns it into a ``zenoh.Config``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["client", "peer", "router"] = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    # Off too (deploy/README.md): a router's gossip hands its peers' locators on, and a
    # loopback locator gossiped to another host names a process on that host instead.
    gossip_scouting: bool = False
    # A router without connect endpoints otherwise waits this long (zenoh default 500 ms)
    # in open(); 0 makes a loopback router open in ~2 ms.
    scouting_delay_ms: int | None = Field(default=None, ge=0)
    # How long opening a session waits for a peer's handshake [ms]; None: zenoh's 10 s.
    open_timeout_ms: int | None = Field(default=None, ge=1, le=60_000)
    loopback_only: bool = False
    tls: TlsSettings | None = None

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints_parse(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        for text in value:
            parse_endpoint(text)
        return value

    @model_validator(mode="after")
    def _consistent(self) -> ZenohSettings:
        connect = [parse_endpoint(e) for e in self.connect]
        listen = [parse_endpoint(e) for e in self.listen]
        if self.mode == "client" and self.listen:
            raise ValueError("a client does not listen; use mode 'peer' or 'router' to listen")
        if self.mode == "client" and not connect and not self.multicast_scouting:
            raise ValueError("a client needs connect endpoints (multicast scouting is off)")
        if self.mode in ("peer", "router") and not listen:
            raise ValueError(
                f"a {self.mode} must listen (e.g. tcp/127.0.0.1:0): a peer that does not "
                "listen receives nothing from other peers"
            )
        for ep in connect:
            if ep.port == 0 or ep.is_unspecified:
                raise ValueError(f"connect endpoint {ep}: needs a concrete host and a port ≠ 0")
        for ep in connect + listen:
            if self.loopback_only and not ep.is_loopback:
                raise ValueError(f"loopback_only: endpoint host {ep.host!r} is not loopback")
            if ep.protocol != "tls" and not ep.is_loopback:
                # Unencrypted and unauthenticated: whoever reaches it may publish commands
                # (SPEC §8). Across hosts, a zenohd gateway with mTLS and access control.
                raise ValueError(
                    f"endpoint {ep.protocol}/{ep.host}:{ep.port}: plain {ep.protocol} beyond "
                    "loopback lets any peer on the network publish commands; valid: a "
                    "loopback host (127.0.0.1, ::1, localhost) or a tls/ endpoint with tls "
                    "settings (deploy/README.md, 'Two hosts')"
                )
            if ep.protocol == "tls" and self.tls is None:
                raise ValueError(f"endpoint {ep.protocol}/{ep.host}:{ep.port} needs tls settings")
        tls = self.tls
        tls_listen = any(ep.protocol == "tls" for ep in listen)
        tls_connect = any(ep.protocol == "tls" for ep in connect)
        if (
            tls is not None
            and tls_listen
            and None in (tls.listen_certificate, tls.listen_private_key)
        ):
            raise ValueError("tls listen endpoints need listen_certificate and listen_private_key")
        if (
            tls is not None
            and tls.enable_mtls
            and tls_connect
            and None in (tls.connect_certificate, tls.connect_private_key)
        ):
            raise ValueError(
                "mTLS connect endpoints need connect_certificate and connect_private_key"
            )
        return self

    def config_entries(self) -> dict[str, Any]:
        """The zenoh config entries (``path -> JSON value``) these settings set."""
        entries: dict[str, Any] = {
            "mode": self.mode,
            "connect/endpoints": list(self.connect),
            "listen/endpoints": list(self.listen),
            "scouting/multicast/enabled": self.multicast_scouting,
            "scouting/gossip/enabled": self.gossip_scouting,
        }
        if self.scouting_delay_ms is not None:
            entries["scouting/delay"] = self.scouting_delay_ms
        if self.open_timeout_ms is not None:
            entries["transport/unicast/open_timeout"] = self.open_timeout_ms
        if self.tls is not None:
            for name, value in self.tls.model_dump().items():
                if value is not None:
                    entries[f"transport/link/tls/{name}"] = (
                        value if isinstance(value, bool) else str(value)
                    )
        return entries


def build_config(settings: ZenohSettings) -> zenoh.Config:
    """Build a ``zenoh.Config`` from validated settings."""
    config = zenoh.Config()
    for path, value in settings.config_entries().items():
        config.insert_json5(path, json.dumps(value))
    return config


@contextmanager
def open_session(settings: ZenohSettings) -> Iterator[zenoh.Session]:
    """Open a session for ``settings`` and always close it on exit.

    Raises:
        SessionError: If zenoh cannot open it (e.g. a client finds no router).
    """
    try:
        session = zenoh.open(build_config(settings))
    except zenoh.ZError as exc:
        raise SessionError(f"cannot open zenoh {settings.mode} session: {exc}") from exc
    try:
        yield session
    finally:
        session.close()


# ---------------------------------------------------------------- loopback helpers (tests)


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_router_settings(port: int) -> ZenohSettings:
    """A router listening on ``tcp/127.0.0.1:<port>``, no scouting of any kind."""
    return ZenohSettings(
        mode="router",
        listen=(f"tcp/127.0.0.1:{port}",),
        gossip_scouting=False,
        scouting_delay_ms=0,
        loopback_only=True,
    )


def loopback_client_settings(port: int) -> ZenohSettings:
    """A client of the loopback router on ``port``."""
    return ZenohSettings(
        mode="client", connect=(f"tcp/127.0.0.1:{port}",), gossip_scouting=False, loopback_only=True
    )


@contextmanager
def loopback_router(port: int) -> Iterator[zenoh.Session]:
    """A router session on ``tcp/127.0.0.1:<port>`` for tests; closed on exit."""
    with open_session(loopback_router_settings(port)) as session:
        yield session


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.0005) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` [s] passed; return its last value."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return bool(predicate())
        time.sleep(poll_s)


# ---------------------------------------------------------------- receiving: latest only


def subscribe_latest(
    session: zenoh.Session, key_expr: str
) -> tuple[zenoh.Subscriber[None], LatestSample]:
    """Declare a callback subscriber feeding a new :class:`LatestSample`.

    The subscriber lives until undeclared or the session closes. (A native alternative
    with no Python callback is ``zenoh.handlers.RingChannel(1)``, without counters.)
    """
    latest = LatestSample()
    return session.declare_subscriber(key_expr, latest.on_sample), latest


# ---------------------------------------------------------------- publishing


def declare_control_publisher(
    session: zenoh.Session, key_expr: str, *, encoding: zenoh.Encoding | None = None
) -> zenoh.Publisher:
    """Publisher for a control topic: REAL_TIME priority, express, drop on congestion."""
    return session.declare_publisher(
        key_expr, encoding=encoding, priority=zenoh.Priority.REAL_TIME, express=True,
        congestion_control=zenoh.CongestionControl.DROP,
    )  # fmt: skip


def declare_event_publisher(
    session: zenoh.Session, key_expr: str, *, encoding: zenoh.Encoding | None = None
) -> zenoh.Publisher:
    """Publisher for an event topic (pedals): REAL_TIME priority, express, block on
    congestion (an event is sent once; it must not be lost)."""
    return session.declare_publisher(
        key_expr, encoding=encoding, priority=zenoh.Priority.REAL_TIME, express=True,
        congestion_control=zenoh.CongestionControl.BLOCK,
    )  # fmt: skip


def declare_data_publisher(
    session: zenoh.Session, key_expr: str, *, encoding: zenoh.Encoding | None = None
) -> zenoh.Publisher:
    """Publisher for state/telemetry: DATA priority, batched, drop on congestion."""
    return session.declare_publisher(
        key_expr, encoding=encoding, priority=zenoh.Priority.DATA, express=False,
        congestion_control=zenoh.CongestionControl.DROP,
    )  # fmt: skip


def has_matching_subscribers(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matches ``publisher`` (its declaration reached us)."""
    # The 1.10.2 stub types matching_status as bool; it is a MatchingStatus object.
    status: Any = publisher.matching_status
    return bool(status.matching)


def live_services(session: zenoh.Session, keys: Keys, within_s: float = 0.5) -> set[str]:
    """Names of the services whose liveliness tokens answer, querying for up to
    ``within_s`` [s] until some do: right after a session opens, a query can come back
    empty before the router has the session's routes (seen on loopback)."""
    prefix = keys.alive_all.removesuffix("*")
    deadline = time.monotonic() + within_s
    while True:
        names = set()
        for reply in session.liveliness().get(keys.alive_all, timeout=0.1):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr).removeprefix(prefix))
        if names or time.monotonic() >= deadline:
            return names
        time.sleep(0.05)  # poll interval of a start-up query, not synchronisation


def declare_alive_token(session: zenoh.Session, keys: Keys, service: str) -> zenoh.LivelinessToken:
    """Declare the liveliness token ``<ns>/pvf/alive/<service>`` (undeclared on session close)."""
    return session.liveliness().declare_token(keys.alive(service))
