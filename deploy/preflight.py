"""What ``--check`` verifies beyond the compose schema, before anything starts.

A service's ``command`` must be one the ``pvf`` CLI accepts (its verb, options and their
values, parsed exactly as the service would parse them), and a built-in or file scenario it
names must load; a ``program`` must be found on the PATH. Without this, ``--set
MODE=turbo`` or ``--scenario nosuch`` passed the check and failed only once started.
"""

from __future__ import annotations

import contextlib
import io
import shlex
import shutil
from pathlib import Path

import typer

from deploy.config import ComposeConfig


def problems(config: ComposeConfig) -> list[str]:
    """One line per service whose command or program would not start."""
    out = []
    for name in config.start_order():
        spec = config.services[name]
        if spec.command is not None:
            why = _command_problem(list(spec.command))
            if why:
                out.append(f"{name}: pvf {shlex.join(spec.command)}: {why}")
        elif spec.program is not None and shutil.which(spec.program[0]) is None:
            out.append(f"{name}: {spec.program[0]}: not found (not a file, not on the PATH)")
    return out


def _command_problem(argv: list[str]) -> str:
    """Why ``pvf argv`` would be refused ("" if it parses and its scenario loads)."""
    from hal.mujoco.scenario import load_scenario
    from pvf.cli.main import app

    group = typer.main.get_command(app)
    root = group.make_context("pvf", [], resilient_parsing=True)
    try:
        verb, command, rest = group.resolve_command(root, argv)  # type: ignore[attr-defined]
        if command is None:
            return f"no such verb {verb!r}"
        # An eager option (--help) prints as it parses: kept off the check's output.
        with contextlib.redirect_stdout(io.StringIO()):
            ctx = command.make_context(verb, rest, parent=root)
    except typer.TyperException as exc:
        return str(exc.format_message())
    except typer.Exit:  # an eager option (--help) ends the command before it runs
        return "it would print and exit (--help?) instead of running a service"
    scenario = ctx.params.get("scenario")
    if isinstance(scenario, str):
        try:
            load_scenario(Path(scenario) if Path(scenario).suffix else scenario)
        except (ValueError, OSError) as exc:
            return f"--scenario {scenario!r}: {' '.join(str(exc).split())}"
    return ""
