"""Start a passive-vf deployment from a compose file and supervise it.

::

    python -m deploy.compose                                  # deploy/compose.yaml, defaults
    python -m deploy.compose --set PORT=7450 --set DURATION=1.5 --until sim
    python -m deploy.compose -f deploy/examples/robot-host.yaml --check

or ``pvf up`` (the same, with options for the usual variables). Each service runs as a
child process (``python -m pvf.cli.main <verb> ...`` with this interpreter), in its own
process group; its output lines are prefixed with its name. Ctrl-C or SIGTERM stops the
services (dependents first: SIGTERM, then SIGKILL after the grace period); a second
Ctrl-C kills them at once.

``--until NAME`` ends the run when NAME exits and returns NAME's exit code (a finite
lockstep run: ``--until sim``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from deploy.config import (
    DEFAULT_COMPOSE,
    ComposeConfig,
    ComposeError,
    declared_vars,
    load_compose,
)
from deploy.preflight import problems
from deploy.supervisor import Supervisor

__all__ = [
    "DEFAULT_COMPOSE",
    "ComposeConfig",
    "ComposeError",
    "declared_vars",
    "describe",
    "load_compose",
    "parse_assignments",
    "run_compose",
]


def run_compose(
    config: ComposeConfig,
    *,
    until: str | None = None,
    out: TextIO | None = None,
    colour: bool | None = None,
) -> int:
    """Run ``config`` until done, a failure, a signal, or ``until`` exits; the exit code.

    Raises:
        ComposeError: if ``until`` names no service of ``config``.
    """
    if until is not None and until not in config.services:
        raise ComposeError(
            f"--until {until!r}: no such service; valid: {', '.join(config.services)}"
        )
    return Supervisor(config, until=until, out=out, colour=colour).run()


def parse_assignments(items: Sequence[str]) -> dict[str, str]:
    """``["PORT=7450", "DURATION=1.5"]`` → ``{"PORT": "7450", "DURATION": "1.5"}``."""
    values: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ComposeError(f"--set {item!r}: expected NAME=VALUE, e.g. PORT=7450")
        values[name] = value
    return values


def describe(config: ComposeConfig) -> list[str]:
    """The resolved plan, one line per service in start order (``--check``)."""
    keys = config.keys
    lines = [f"watch: {', '.join(config.zenoh.connect)}, namespace {config.namespace!r}"]
    for name in config.start_order():
        spec = config.services[name]
        argv = "pvf " + shlex.join(spec.command) if spec.command else shlex.join(spec.program or ())
        ready = spec.ready.describe(keys) if spec.ready else "when started"
        after = f" after {', '.join(spec.depends_on)}" if spec.depends_on else ""
        r = spec.restart
        restart = r.policy if r.policy == "no" else f"{r.policy} (max {r.max_restarts})"
        lines.append(f"{name}: {argv}\n    ready: {ready}{after}; restart: {restart}")
    return lines


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m deploy.compose",
        description="Run the passive-vf services as supervised processes.",
    )
    p.add_argument("-f", "--file", type=Path, default=DEFAULT_COMPOSE, help="compose file")
    p.add_argument(
        "--set",
        dest="values",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a variable of the file's vars: (repeatable)",
    )
    p.add_argument("--until", metavar="SERVICE", help="exit when SERVICE exits, with its code")
    p.add_argument("--check", action="store_true", help="validate, print the plan, exit")
    p.add_argument("--no-colour", action="store_true", help="never colour the prefixes")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The ``python -m deploy.compose`` entry point; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        config = load_compose(args.file, parse_assignments(args.values))
        found = problems(config)
        if found:
            for line in found:
                print(f"error: {line}", file=sys.stderr)
            return 2
        if args.check:
            print("\n".join(describe(config)))
            return 0
        return run_compose(config, until=args.until, colour=False if args.no_colour else None)
    except ComposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C before the services start (the file's checks)
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
