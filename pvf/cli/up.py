"""``pvf up``: the whole system (simulated dVRK + the four services) as supervised processes,
through :mod:`deploy.compose` and ``deploy/compose.yaml``."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import ModuleType

import typer

from pvf.cli.common import ENV_ENDPOINT, ENV_NAMESPACE, split_endpoints
from pvf.cli.errors import CLIError, run_guarded


def register(app: typer.Typer) -> None:
    """Add ``up`` to ``app``."""

    @app.command()
    def up(
        scenario: str | None = typer.Option(
            None, help="built-in name or a scenario YAML file (default: the file's, 'default')"
        ),
        lockstep: bool | None = typer.Option(
            None,
            "--lockstep/--realtime",
            help="step with the controllers, or on the wall clock (default: the file's, lockstep)",
        ),
        duration: float | None = typer.Option(
            None,
            "--duration",
            min=0.001,
            max=3600.0,
            help="simulated time in s (default: the scenario's)",
        ),
        port: int | None = typer.Option(
            None, "--port", min=1, max=65535, help="router port (default: the file's, 7447)"
        ),
        compose: Path | None = typer.Option(
            None, "--compose", help="compose file (default: deploy/compose.yaml)"
        ),
        until: str | None = typer.Option(
            None, "--until", help="end the run when this service exits (default: sim; '' for none)"
        ),
        values: list[str] = typer.Option(
            [], "--set", metavar="NAME=VALUE", help="any other variable of the compose file"
        ),
        check: bool = typer.Option(False, "--check", help="print the resolved plan and exit"),
    ) -> None:
        """Run the whole system, one process per service (simulation by default)."""

        def body() -> int:
            c = _compose_module()
            given = {  # only what was given: the file's vars: hold the defaults
                name: value
                for name, value in (
                    ("SCENARIO", scenario),
                    (
                        "MODE",
                        None if lockstep is None else ("lockstep" if lockstep else "realtime"),
                    ),
                    ("PORT", None if port is None else str(port)),
                    ("DURATION", None if duration is None else f"{duration:g}"),
                )
                if value is not None
            }
            try:
                assigned = c.parse_assignments(values)
                env = _from_environment(given, assigned, c.declared_vars(compose))
                config = c.load_compose(compose, {**given, **assigned}, defaults=env)
            except c.ComposeError as exc:
                raise CLIError(str(exc)) from None
            target = ("sim" if "sim" in config.services else None) if until is None else until
            if target and target not in config.services:
                raise CLIError(
                    f"--until {target!r}: no such service; valid: {', '.join(config.services)}"
                )
            found = c.problems(config)  # before anything starts: each command parses
            if found:
                raise CLIError("; ".join(found))
            if check:
                typer.echo("\n".join(c.describe(config)))
                return 0
            typer.echo(_banner(config.vars, config.zenoh.connect, config.namespace))
            typer.echo(
                f"pvf up: {', '.join(config.start_order())}; "
                + (f"ends when {target} exits; " if target else "")
                + "Ctrl-C (or SIGTERM) stops everything"
            )
            return int(c.run_compose(config, until=target or None))

        code = run_guarded(body)
        if code:
            raise typer.Exit(code=code)


def _from_environment(
    given: dict[str, str], assigned: dict[str, str], declared: frozenset[str]
) -> dict[str, str]:
    """The compose variables NAMESPACE and ROUTER from ``$PVF_NAMESPACE`` and
    ``$PVF_ZENOH``, for a file that ``declared`` them, where the command line did not set
    them: the operator verbs (status, pedal, mode) of the same shell look there, and a
    system started elsewhere had them say that nothing answered (review finding)."""
    out: dict[str, str] = {}
    namespace = os.environ.get(ENV_NAMESPACE)
    if namespace is not None and "NAMESPACE" in declared and "NAMESPACE" not in assigned:
        out["NAMESPACE"] = namespace
    text = os.environ.get(ENV_ENDPOINT, "")
    endpoints = split_endpoints(text)  # (as the verbs read it)
    taken = "PORT" in given or {"ROUTER", "HOST", "PORT"} & set(assigned)
    if endpoints and "ROUTER" in declared and not taken:
        if len(endpoints) > 1:
            raise CLIError(
                f"{ENV_ENDPOINT}={text!r}: pvf up's simulator listens on one endpoint; "
                f"give one, or --port / --set ROUTER=..."
            )
        out["ROUTER"] = endpoints[0]
    return out


def _banner(values: dict[str, str], connect: tuple[str, ...], namespace: str) -> str:
    """``pvf up: scenario 'default', lockstep, 1.5 s; Zenoh router listening on ...``."""
    parts = []
    if "SCENARIO" in values:
        parts.append(f"scenario {values['SCENARIO']!r}")
    if "MODE" in values:
        parts.append({"realtime": "real time"}.get(values["MODE"], values["MODE"]))
    if "DURATION" in values:
        parts.append(f"{values['DURATION']} s" if values["DURATION"] else "the scenario's duration")
    where = f"Zenoh router listening on {', '.join(connect)}"
    return f"pvf up: {', '.join([*parts, where])}" + (
        f", namespace {namespace!r}" if namespace else ""
    )


def _compose_module() -> ModuleType:
    """Import :mod:`deploy.compose`, from the source tree next to ``pvf`` if ``deploy`` is
    not installed as a package (it is a top-level directory of the repository)."""
    try:
        import deploy.compose as compose
    except ModuleNotFoundError:
        root = Path(__file__).resolve().parents[2]
        if not (root / "deploy" / "compose.py").is_file():
            raise CLIError(
                f"cannot find the deploy package (looked in {root}); run from a source "
                "checkout of passive-vf"
            ) from None
        sys.path.insert(0, str(root))
        import deploy.compose as compose
    return compose
