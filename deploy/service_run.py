"""One service's run under :class:`~deploy.supervisor.Supervisor`: its state, its current
process and the threads copying that process's output into the prefixed log
(:class:`~deploy.logmux.LogMux`), how its command line and environment are built, and its
readiness check (a liveliness token seen, or a TCP port accepting connections).
"""

from __future__ import annotations

import math
import os
import shlex
import socket
import subprocess
import time
from dataclasses import dataclass, field

from deploy.config import ComposeConfig, ServiceSpec
from deploy.logmux import LogMux, Pump
from deploy.process import spawn
from pvf.zenoh_session import parse_endpoint

# The longest a drain waits for an exited process's last lines [s] (see drain()).
DRAIN_MAX_S = 10.0


@dataclass
class ServiceRun:
    """A service of the compose file, across its restarts (at most one process at a time)."""

    name: str
    spec: ServiceSpec
    state: str = "pending"  # pending | starting | ready | backoff | exited
    popen: subprocess.Popen[bytes] | None = None
    pumps: list[Pump] = field(default_factory=list)
    restarts: int = 0
    deadline: float = math.inf  # readiness deadline, time.monotonic() [s]
    restart_at: float = math.inf  # when to start it again, time.monotonic() [s]

    @property
    def token(self) -> str | None:
        """The liveliness token whose appearance makes it ready, if that is its check."""
        return self.spec.ready.liveliness if self.spec.ready is not None else None

    def command_line(self, python: str) -> tuple[list[str], str]:
        """Its argv (a ``pvf`` verb runs under ``python``) and that argv as shown in the log."""
        spec = self.spec
        argv = (
            [python, "-m", "pvf.cli.main", *spec.command]
            if spec.command is not None
            else list(spec.program or ())
        )
        shown = "pvf " + shlex.join(spec.command) if spec.command else shlex.join(argv)
        return argv, shown

    def launch(self, argv: list[str], shown: str, config: ComposeConfig, log: LogMux) -> None:
        """Spawn ``argv`` in its own process group, pump its output into ``log`` and start
        its readiness clock. Raises :class:`OSError` if the program cannot be started."""
        env = {
            **os.environ,
            "PYTHONUNBUFFERED": "1",  # line by line through the pipes, unless overridden
            **config.env,
            **self.spec.env,
            "PVF_NAMESPACE": config.namespace,
            # How many times this service was restarted (a restarted VF engine says what
            # that means for its tank: pvf/cli/services.py).
            "PVF_RESTARTS": str(self.restarts),
        }
        popen = spawn(argv, env)
        log.say(f"started {self.name} (pid {popen.pid}): {shown}")  # before its output
        self.popen = popen
        self.pumps = [log.pump(self.name, p) for p in (popen.stdout, popen.stderr) if p]
        self.state = "starting"
        ready = self.spec.ready
        self.deadline = time.monotonic() + (ready.timeout_s if ready else 0.0)

    def is_ready(self, live: set[str], probe: bool, probe_timeout_s: float) -> bool:
        """Whether its readiness check passes: its token is in ``live``, or (only when
        ``probe``) its TCP endpoint accepts a connection within ``probe_timeout_s`` [s]."""
        ready = self.spec.ready
        if ready is None:
            return True
        if ready.liveliness is not None:
            return ready.liveliness in live
        if not probe or ready.tcp is None:
            return False
        ep = parse_endpoint(ready.tcp)
        try:
            with socket.create_connection((ep.host, ep.port), timeout=probe_timeout_s):
                return True
        except OSError:
            return False

    def drain(self) -> None:
        """Wait for the pumps to copy its exited process's last lines: for as long as each
        copies, 2 s more per pipe, and DRAIN_MAX_S in all (a pipe that a stray grandchild
        holds open, and writes to, never ends; the supervisor's one loop, and its
        signals, wait here: review finding). Cut at 2 s, a slow reader had lost a child's
        last thousand lines, its traceback or summary, printed after the verdict."""
        deadline = time.monotonic() + DRAIN_MAX_S
        for pump in self.pumps:  # the child's last lines come before our verdict on it
            while pump.is_alive():
                copied = pump.lines
                pump.join(timeout=min(2.0, max(deadline - time.monotonic(), 0.0)))
                if pump.lines == copied or time.monotonic() >= deadline:
                    break  # no line in 2 s (held open, not copying), or time is up
        self.pumps = []
