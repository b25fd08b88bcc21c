"""``pvf pedal | mode | tare | status | record``: talk to a running system."""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import typer
import zenoh

from hal.interfaces import PEDAL_BUTTON, PedalState
from pvf.cli.common import (
    ENV_ZENOH_CONFIG,
    client_settings,
    keys_for,
    namespace_default,
    stop_on_signals,
    zenoh_reason,
)
from pvf.cli.errors import CLIError, run_guarded
from pvf.keys import Keys
from pvf.zenoh_session import (
    build_config,
    declare_event_publisher,
    has_matching_subscribers,
    live_services,
    wait_until,
)
from services.vf_engine.io_types import Mode

if TYPE_CHECKING:
    from pvf.messages import _Msg

CONNECT = typer.Option(
    None, "--connect", help="router endpoint(s) [default: $PVF_ZENOH or tcp/127.0.0.1:7447]"
)
NAMESPACE = typer.Option(None, "--namespace", help="key namespace [default: $PVF_NAMESPACE]")
MATCH_TIMEOUT_S = 2.0  # how long a one-shot event waits for its subscribers to match [s]


class PedalName(StrEnum):
    COAG = "coag"
    CLUTCH = "clutch"


class PedalAction(StrEnum):
    PRESS = "press"
    RELEASE = "release"
    TAP = "tap"


# The verbs say "press"; the pedal states (and their Joy buttons) are the HAL's.
_STATE = {
    PedalAction.RELEASE: PedalState.RELEASED,
    PedalAction.PRESS: PedalState.PRESSED,
    PedalAction.TAP: PedalState.TAP,
}


def open_system(
    connect: str | None, namespace: str | None, need: str | None = None
) -> tuple[zenoh.Session, Keys, str]:
    """A client session to the system; raises a clear error if no service answers, or
    if ``need`` (a service name) is not among those that do."""
    settings = client_settings(connect)
    if settings.mode != "client" or not settings.connect:
        # Only $PVF_ZENOH_CONFIG can give one: a router or peer there would open a
        # listening session and then report an empty endpoint (review finding).
        raise CLIError(
            f"${ENV_ZENOH_CONFIG}: mode {settings.mode!r} with connect {list(settings.connect)}; "
            "valid for talking to a running system: mode 'client' with connect endpoints"
        )
    endpoint = ", ".join(settings.connect)
    keys = keys_for(namespace if namespace is not None else namespace_default())
    try:
        session = zenoh.open(build_config(settings))
    except zenoh.ZError as exc:
        raise CLIError(
            f"no Zenoh router answers at {endpoint}; is the system up? ({zenoh_reason(exc)})"
        ) from None
    try:
        alive = alive_services(session, keys)
    except BaseException:
        session.close()
        raise
    if not alive:
        session.close()
        raise CLIError(
            f"no passive-vf service answers at {endpoint} (namespace {keys.namespace!r})"
        )
    if need is not None and need not in alive:
        session.close()
        raise CLIError(f"no {need} service runs at {endpoint}; alive: {', '.join(alive)}")
    return session, keys, endpoint


def alive_services(session: zenoh.Session, keys: Keys, within_s: float = 0.5) -> list[str]:
    """Names of the services whose liveliness tokens are visible, sorted."""
    return sorted(live_services(session, keys, within_s))


def register(app: typer.Typer) -> None:
    """Add the operator verbs to ``app``."""

    @app.command()
    def pedal(
        name: PedalName = typer.Argument(..., help="coag or clutch"),
        action: PedalAction = typer.Argument(..., help="press, release or tap"),
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
    ) -> None:
        """Press, release or tap a foot pedal of the running system."""
        from hal.crtk.codec import encode_joy

        def body() -> None:
            # The service that acts on the pedal must be up: a recorder (or any other
            # subscriber) would match the publisher too, and the event would be lost.
            consumer = "vf_engine" if name is PedalName.COAG else "slave"
            session, keys, _ = open_system(connect, namespace, need=consumer)
            with session:
                key = keys.footpedals.coag if name is PedalName.COAG else keys.footpedals.clutch
                pub = declare_event_publisher(session, key)  # an event: never dropped
                # Sent once, so only once a subscriber has matched this new session: a put
                # before that reaches nobody, and the press would be lost in silence.
                if not wait_until(lambda: has_matching_subscribers(pub), MATCH_TIMEOUT_S):
                    pub.undeclare()
                    raise CLIError(
                        f"nothing subscribes to {key} (no slave or VF engine takes the "
                        f"{name.value} pedal); the event was not sent"
                    )
                pub.put(encode_joy(time.time_ns(), [PEDAL_BUTTON[_STATE[action]]]))
                pub.undeclare()
            typer.echo(f"pedal {name.value}: {action.value}")

        run_guarded(body)

    @app.command()
    def mode(
        name: Mode = typer.Argument(..., help="off, pose or geometry"),
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        timeout: float = typer.Option(
            2.0, min=0.1, max=60.0, help="wait this long for the engine [s]"
        ),
    ) -> None:
        """Switch the VF engine's mode and wait until it reports the new mode."""
        from pvf.messages import ModeCommand, VFState, encode

        def body() -> None:
            session, keys, _ = open_system(connect, namespace, need="vf_engine")
            with session:
                state = _send_until(
                    session,
                    keys.pvf.mode,
                    lambda: encode(ModeCommand(t_s=time.time(), seq=0, mode=name.value)),
                    keys.pvf.vf_state,
                    VFState,
                    lambda s: s.mode == name.value,
                    timeout,
                )
            if state is None:
                raise CLIError(
                    f"the VF engine did not report mode {name.value!r} within {timeout} s"
                )
            typer.echo(f"mode: {state.mode} (phase {state.phase}, k = {state.k_n_per_m:.0f} N/m)")

        run_guarded(body)

    @app.command()
    def tare(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        timeout: float = typer.Option(
            2.0, min=0.1, max=60.0, help="wait this long for the trocar service [s]"
        ),
    ) -> None:
        """Re-tare the trocar force sensor and wait for the result; refused while the tool
        touches the tissue, aborted if it touches during the tare."""
        from pvf.messages import TareCommand, TrocarState, encode

        def body() -> None:
            session, keys, _ = open_system(connect, namespace, need="trocar_sensor")
            with session:
                key = keys.pvf.trocar_state
                # The service's counters before we ask: a refusal is one more than these.
                base = _wait_state(session, key, TrocarState, lambda s: True, timeout)
                if base is None:
                    raise CLIError(f"no trocar state on {key} within {timeout} s")
                # A repeat only restarts the tare: harmless until the service reports it.
                started = _send_until(
                    session,
                    keys.pvf.trocar_tare,
                    lambda: encode(TareCommand(t_s=time.time(), seq=0)),
                    key,
                    TrocarState,
                    lambda s: s.taring or s.tares_refused > base.tares_refused,
                    timeout,
                )
                if started is None:
                    raise CLIError(f"the trocar service did not start a tare within {timeout} s")
                if not started.taring:
                    raise CLIError(
                        "the trocar service refused the tare: the tool is in or near contact "
                        f"({started.norm_n:.2f} N; the bias would absorb the tissue force); "
                        "lift the tool and retry"
                    )
                # Now only wait (another put would start the tare again).
                ended = _wait_state(session, key, TrocarState, lambda s: not s.taring, timeout)
            if ended is None:
                raise CLIError(f"the trocar service did not finish the tare within {timeout} s")
            if ended.tares_taken > started.tares_taken:
                typer.echo("trocar: tared (the sensor's bias was measured again)")
                return
            kept = (
                "it stays untared: no contact is reported until a tare succeeds"
                if ended.untared
                else "the old bias stays"
            )  # (a restarted service has no bias to keep: review finding)
            raise CLIError(
                "the trocar service aborted the tare: the force changed while it measured "
                f"(the tool touched something); {kept}; keep the tool clear and retry"
            )

        run_guarded(body)

    @app.command()
    def status(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        watch: bool = typer.Option(False, "--watch", help="stay live, refreshing every second"),
        window: float = typer.Option(1.0, min=0.2, max=10.0, help="sampling window [s]"),
    ) -> None:
        """A snapshot of the running system: services, loop rates, mode, stiffness, tank."""
        from pvf.cli.status_view import StatusProbe

        def body() -> None:
            session, keys, endpoint = open_system(connect, namespace)
            with session:
                probe = StatusProbe(session, keys)
                try:
                    while True:
                        probe.reset()
                        time.sleep(window)  # a sampling window, not synchronisation
                        typer.echo(probe.render(endpoint, alive_services(session, keys), window))
                        if not watch:
                            break
                except KeyboardInterrupt:
                    pass
                finally:
                    probe.close()

        run_guarded(body)

    @app.command()
    def record(
        file: Path = typer.Argument(..., help="output .mcap file"),
        duration: float | None = typer.Option(
            None, "--duration", min=0.01, max=86400.0, help="[s]; default: until Ctrl-C"
        ),
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        force: bool = typer.Option(False, "--force", help="overwrite FILE if it exists"),
    ) -> None:
        """Record every message under the namespace to MCAP (ROS 2 schemas; Foxglove reads
        it), until Ctrl-C, SIGTERM or SIGHUP (the file is then closed readable) or the
        duration."""
        from pvf.recorder import McapRecorder

        def body() -> None:
            if file.exists() and not force:
                raise CLIError(f"{file} exists; give --force to overwrite it")
            # The handlers before the file opens: a signal must close it.
            with stop_on_signals() as stop:
                session, keys, _ = open_system(connect, namespace)
                with session, McapRecorder(session, keys, file) as rec:
                    typer.echo(f"recording to {file}" + ("" if duration else "; Ctrl-C to stop"))
                    stop.wait(duration)  # None: until a signal
            typer.echo(f"recorded {rec.count} messages ({rec.unknown} on unknown keys) to {file}")

        run_guarded(body)


M = TypeVar("M", bound="_Msg")


def _wait_state(
    session: zenoh.Session,
    state_key: str,
    state_type: type[M],
    done: Callable[[M], bool],
    timeout_s: float,
) -> M | None:
    """The first ``state_type`` state on ``state_key`` satisfying ``done`` within
    ``timeout_s`` [s], or None; nothing is sent."""
    return _send_until(session, None, bytes, state_key, state_type, done, timeout_s)


def _send_until(
    session: zenoh.Session,
    key: str | None,
    payload: Callable[[], bytes],
    state_key: str,
    state_type: type[M],
    done: Callable[[M], bool],
    timeout_s: float,
) -> M | None:
    """Put ``payload()`` on ``key`` (``None``: nothing) every 0.2 s until a ``state_type``
    state on ``state_key`` satisfies ``done`` (returned) or ``timeout_s`` [s] passes
    (None).

    Again and again because a put before the service's subscriber has matched this new
    session is lost; the commands sent this way are idempotent.
    """
    from pvf.channels import LatestSample
    from pvf.messages import decode
    from pvf.node import Inbox

    latest = LatestSample()
    box: Inbox[M] = Inbox(state_key, lambda b: decode(state_type, b), channel=latest)
    sub = session.declare_subscriber(state_key, latest.on_sample)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if key is not None:
                session.put(key, payload())
            state = box.wait(done, timeout_s=0.2)
            if state is not None:
                return state
        return None
    finally:
        sub.undeclare()
