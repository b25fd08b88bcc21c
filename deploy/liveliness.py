"""The supervisor's view of which services are live: ``<ns>/pvf/alive/*`` tokens.

A client session to the deployment's router, opened lazily (the router is one of the
services, so it may not listen yet), with one liveliness subscriber. The callback only
forwards ``(name, alive)`` to a queue: no zenoh calls and no waiting on zenoh's thread.
"""

from __future__ import annotations

from collections.abc import Callable

import zenoh

from pvf.keys import Keys
from pvf.zenoh_session import ZenohSettings, build_config, live_services

OPEN_TIMEOUT_MS = 1000  # [ms]; a loopback handshake takes a few


class LivelinessWatch:
    """Tracks live service tokens; :meth:`try_open` until it returns True, then
    :meth:`close` (always: an open session with callbacks hangs interpreter exit)."""

    def __init__(
        self,
        connect: tuple[str, ...],
        keys: Keys,
        on_change: Callable[[str, bool], None],
    ):
        # A short handshake wait: the watch opens on the supervisor's loop, and something
        # on the port that accepts TCP but speaks no Zenoh held it 10 s per attempt, past
        # the readiness timeout and Ctrl-C (review finding).
        self.settings = ZenohSettings(
            mode="client", connect=connect, open_timeout_ms=OPEN_TIMEOUT_MS
        )
        self.keys = keys
        self._on_change = on_change
        self._session: zenoh.Session | None = None
        self._subscriber: zenoh.Subscriber[None] | None = None
        self.last_error = ""

    @property
    def is_open(self) -> bool:
        return self._session is not None

    def try_open(self) -> bool:
        """Open the session and subscribe; False (and :attr:`last_error`) if the router
        does not answer yet. A failed attempt on loopback returns in a few ms."""
        if self._session is not None:
            return True
        try:
            session = zenoh.open(build_config(self.settings))
        except zenoh.ZError as exc:
            self.last_error = " ".join(str(exc).split(" at ")[0].split())
            return False
        prefix = self.keys.alive_all.removesuffix("*")

        def on_sample(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr).removeprefix(prefix)
            self._on_change(name, sample.kind == zenoh.SampleKind.PUT)

        self._subscriber = session.liveliness().declare_subscriber(
            self.keys.alive_all, on_sample, history=True
        )
        self._session = session
        return True

    def live_now(self, within_s: float = 0.5) -> set[str]:
        """The service names whose tokens are live (the watch must be open)."""
        if self._session is None:
            return set()
        return live_services(self._session, self.keys, within_s)

    def close(self) -> None:
        """Undeclare and close (idempotent)."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        if self._session is not None:
            self._session.close()
            self._session = None
