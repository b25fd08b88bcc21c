"""Options shared by the ``pvf`` verbs: where Zenoh is, which namespace, config files."""

from __future__ import annotations

import contextlib
import os
import re
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

import typer
import yaml
from pydantic import BaseModel, ValidationError

from hal.config_io import load_yaml
from pvf.cli.errors import CLIError
from pvf.config_errors import describe
from pvf.keys import Keys
from pvf.zenoh_session import ZenohSettings

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENV_ENDPOINT = "PVF_ZENOH"  # e.g. tcp/127.0.0.1:7447 (comma-separated for several)
ENV_NAMESPACE = "PVF_NAMESPACE"

M = TypeVar("M", bound=BaseModel)
T = TypeVar("T")


def endpoint_default() -> str:
    """The router endpoint: ``$PVF_ZENOH`` or ``tcp/127.0.0.1:7447``."""
    return os.environ.get(ENV_ENDPOINT, DEFAULT_ENDPOINT)


def namespace_default() -> str:
    """The key namespace: ``$PVF_NAMESPACE`` or none."""
    return os.environ.get(ENV_NAMESPACE, "")


ENV_ZENOH_CONFIG = "PVF_ZENOH_CONFIG"  # a YAML file of ZenohSettings (TLS, mode, endpoints)


def client_settings(connect: str | None) -> ZenohSettings:
    """A client session connecting to the comma-separated endpoints in ``connect``
    (``None``: ``$PVF_ZENOH`` or the default).

    If ``$PVF_ZENOH_CONFIG`` names a YAML file, it is validated as :class:`ZenohSettings`
    (mode, endpoints, TLS/mTLS certificates) and used; that is how a multi-host deployment
    gives every service its certificates (deploy/README.md). An explicit ``connect`` still
    names the endpoints then (the file's TLS settings stay).
    """
    path = os.environ.get(ENV_ZENOH_CONFIG)
    if path:
        settings = load_config(ZenohSettings, Path(path))
        if connect is None:
            return settings
        return ZenohSettings.model_validate(
            {**settings.model_dump(), "connect": _endpoints(connect)}
        )
    return ZenohSettings(
        mode="client", connect=_endpoints(endpoint_default() if connect is None else connect)
    )


def split_endpoints(text: str) -> tuple[str, ...]:
    """The endpoints of a comma-separated list (``--connect``, ``$PVF_ZENOH``), stripped,
    empty items dropped."""
    return tuple(e.strip() for e in text.split(",") if e.strip())


def _endpoints(text: str) -> tuple[str, ...]:
    endpoints = split_endpoints(text)
    if not endpoints:  # ('' fell back to the default endpoint, unsaid: fuzz finding)
        raise CLIError(f"--connect {text!r}: no endpoint; give e.g. tcp/127.0.0.1:7447")
    return endpoints


def zenoh_reason(exc: BaseException) -> str:
    """Zenoh's error message without the Rust source locations it carries (one at its
    end, one per error it wraps, in brackets)."""
    text = re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", str(exc))
    return " ".join(text.split()).rstrip("!.")


def enter_listening(
    stack: contextlib.ExitStack,
    open_: Callable[[], contextlib.AbstractContextManager[T]],
    listen: str,
) -> T:
    """Open (``open_()``) and enter, on ``stack``, a session listening on ``listen``; a
    port that is taken, or an endpoint Zenoh refuses, is one error line, not Zenoh's own
    message with its Rust source locations."""
    try:
        return stack.enter_context(open_())
    except Exception as exc:  # zenoh raises its own error type on a failed open
        if type(exc).__name__ == "ZError":
            raise CLIError(f"cannot listen on {listen}: {zenoh_reason(exc)}") from None
        raise


def router_settings(listen: str) -> ZenohSettings:
    """A router session listening on ``listen`` (no scouting, opens in ~ms)."""
    return ZenohSettings(
        mode="router",
        listen=tuple(e.strip() for e in listen.split(",") if e.strip()),
        scouting_delay_ms=0,
    )


def load_config(model: type[M], path: Path | None) -> M:
    """Validate ``path`` (YAML or JSON) as ``model``; the defaults if ``path`` is None."""
    if path is None:
        return model()
    try:
        data = load_yaml(path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise CLIError(f"cannot read config {path}: {exc}") from None
    except RecursionError:
        raise CLIError(f"cannot read config {path}: nested too deeply") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise CLIError(f"invalid configuration {path}: {describe(exc, model)}") from None


def keys_for(namespace: str) -> Keys:
    """Keys under ``namespace`` (validated)."""
    return Keys(namespace=namespace)


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by Ctrl-C, SIGTERM or SIGHUP (a closed terminal), for loops that stop
    cleanly between ticks; the previous handlers come back when the block ends (a verb
    run inside another program, e.g. a test, must not leave it deaf to signals)."""
    import signal

    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    signals = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
    old = {sig: signal.signal(sig, _stop) for sig in signals}
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def serve_until_interrupted(target: object, *args: object, **kwargs: object) -> None:
    """Run a service loop in this thread; Ctrl-C, SIGTERM or SIGHUP stops it cleanly."""
    with stop_on_signals() as stop:
        target(*args, stop=stop, **kwargs)  # type: ignore[operator]


RT_PRIORITY = typer.Option(
    None,
    "--rt-priority",
    min=1,
    max=99,
    help="run under SCHED_FIFO at this priority (1-99; needs CAP_SYS_NICE or ulimit -r)",
)


def apply_rt_priority(priority: int | None) -> None:
    """SCHED_FIFO at ``priority`` for this process's threads to come (None: leave as is);
    call it before any Zenoh session opens."""
    if priority is None:
        return
    from pvf.realtime import RealtimeError, set_realtime_priority

    try:
        set_realtime_priority(priority)
    except RealtimeError as exc:
        raise CLIError(str(exc)) from None
