"""Turn expected failures into one error line and a non-zero exit code."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from typing import TypeVar

import typer
from pydantic import ValidationError

from pvf.config_errors import describe
from pvf.interrupt import Terminated

T = TypeVar("T")


class CLIError(Exception):
    """A failure whose message is meant for the operator, printed as is."""


def run_guarded(fn: Callable[[], T]) -> T:
    """Run ``fn``; on an expected error print ``error: ...`` and exit with code 2.

    Set ``PVF_DEBUG=1`` to see the traceback instead.
    """
    try:
        return fn()
    except KeyboardInterrupt as exc:
        typer.echo("interrupted", err=True)
        signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
        raise typer.Exit(code=128 + signum) from None
    except Exception as exc:  # every failure becomes one line; PVF_DEBUG=1 shows the trace
        if os.environ.get("PVF_DEBUG"):
            raise
        typer.echo(f"error: {_one_line(exc)}", err=True)
        raise typer.Exit(code=2) from None


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, ValidationError):  # one not caught where its model was known
        return "invalid configuration: " + describe(exc)
    return " ".join(str(exc).split()) or type(exc).__name__
