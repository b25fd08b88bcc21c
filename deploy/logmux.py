"""One output stream for many processes: each line prefixed with its service's name.

``master | ...`` (coloured per service when the output is a terminal and ``NO_COLOR`` is
unset). Lines are written whole under a lock, so two services never interleave mid-line.
"""

from __future__ import annotations

import os
import threading
from typing import IO, TextIO

_COLOURS = (36, 33, 32, 35, 34, 96, 93, 92, 95, 94)  # cyan, yellow, green, ... (no red)
_RED = 31
_BOLD = 1  # the supervisor's own lines
SUPERVISOR = "compose"


class LogMux:
    """Writes prefixed lines to ``out``; one reader thread per child pipe."""

    def __init__(self, out: TextIO, names: list[str], colour: bool | None = None):
        self._out = out
        self._lock = threading.Lock()
        self._width = max(len(n) for n in [*names, SUPERVISOR])
        if colour is None:
            colour = _isatty(out) and not os.environ.get("NO_COLOR")
        self._colour = {n: _COLOURS[i % len(_COLOURS)] for i, n in enumerate(names)}
        self._use_colour = colour

    def line(self, name: str, text: str, error: bool = False) -> None:
        """Write one line for ``name`` (``error`` prints the prefix in red)."""
        prefix = f"{name:<{self._width}} |"
        if self._use_colour:
            code = _RED if error else self._colour.get(name, _BOLD)
            prefix = f"\x1b[{code}m{prefix}\x1b[0m"
        with self._lock:
            try:
                self._out.write(f"{prefix} {text.rstrip()}\n")
                self._out.flush()
            except (OSError, ValueError):  # our output went away (closed pipe): keep going
                pass

    def say(self, text: str, error: bool = False) -> None:
        """A line from the supervisor itself."""
        self.line(SUPERVISOR, text, error)

    def pump(self, name: str, pipe: IO[bytes]) -> Pump:
        """Start a daemon thread copying ``pipe``'s lines until EOF; returns it."""
        pump = Pump(self, name, pipe)
        pump.start()
        return pump


class Pump(threading.Thread):
    """A daemon thread copying one pipe's lines to a :class:`LogMux` until EOF.

    Attributes:
        lines: Lines copied so far (how a drain tells this pump still copying).
    """

    def __init__(self, log: LogMux, name: str, pipe: IO[bytes]) -> None:
        super().__init__(name=f"log-{name}", daemon=True)
        self.log, self.service, self.pipe = log, name, pipe
        self.lines = 0

    def run(self) -> None:
        with self.pipe:
            for raw in iter(self.pipe.readline, b""):
                self.log.line(self.service, raw.decode("utf-8", errors="replace"))
                self.lines += 1


def _isatty(out: TextIO) -> bool:
    try:
        return out.isatty()
    except (AttributeError, ValueError):
        return False
