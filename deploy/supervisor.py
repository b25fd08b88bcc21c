"""Run a :class:`~deploy.config.ComposeConfig`: start in order, wait for readiness,
restart per policy, stop cleanly, and return the run's exit code.

Everything happens on the caller's (main) thread in one event loop; other threads only
copy log lines (:class:`~deploy.logmux.LogMux`) or forward liveliness changes and
signals into a :class:`queue.SimpleQueue` (whose ``put`` is safe in a signal handler).

Exit code: the ``until`` service's own code when it ends the run; 1 if a required
service failed or was not ready in time; ``128 + N`` when stopped by signal N; else 0.
"""

from __future__ import annotations

import math
import os
import queue
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, TextIO

from deploy.config import ComposeConfig, ServiceSpec
from deploy.liveliness import LivelinessWatch
from deploy.logmux import LogMux
from deploy.process import describe_exit, has_exited, reap, shell_code, signal_group, spawn
from pvf.zenoh_session import parse_endpoint

TICK_S = 0.05  # event-loop period: exits are polled, everything else is an event
PROBE_EVERY_S = 0.1  # zenoh session attempts and TCP readiness probes
_Handler = Callable[[int, FrameType | None], Any] | int | None


@dataclass
class _Service:
    name: str
    spec: ServiceSpec
    state: str = "pending"  # pending | starting | ready | backoff | exited
    popen: subprocess.Popen[bytes] | None = None
    pumps: list[threading.Thread] = field(default_factory=list)
    restarts: int = 0
    deadline: float = math.inf  # readiness deadline, time.monotonic() [s]
    restart_at: float = math.inf


class Supervisor:
    """Use once: ``code = Supervisor(config).run()``."""

    def __init__(
        self,
        config: ComposeConfig,
        *,
        until: str | None = None,
        out: TextIO | None = None,
        colour: bool | None = None,
        python: str = sys.executable,
    ):
        if until is not None and until not in config.services:
            raise ValueError(
                f"--until {until!r}: no such service; valid: {', '.join(config.services)}"
            )
        self.config = config
        self.until = until
        self.python = python
        order = config.start_order()
        self.services = {n: _Service(n, config.services[n]) for n in order}
        self.log = LogMux(out or sys.stdout, order, colour)
        self._events: queue.SimpleQueue[tuple[str, str, bool]] = queue.SimpleQueue()
        self._live: set[str] = set()
        self._watch = LivelinessWatch(
            config.zenoh.connect, config.keys, lambda n, a: self._events.put(("live", n, a))
        )
        self._last_probe = -math.inf
        self._all_ready_said = False

    # ------------------------------------------------------------------ public
    def run(self) -> int:
        """Start everything, supervise until done, stop everything; the exit code."""
        old = self._install_signals()
        try:
            code = self._loop()
        finally:
            self._watch.close()
            self._stop_all()
            for signum, handler in old.items():
                signal.signal(signum, handler)
        self.log.say(f"all stopped; exit code {code}")
        return code

    # ------------------------------------------------------------------ main loop
    def _loop(self) -> int:
        while True:
            now = time.monotonic()
            code = self._start_pending()  # an exit code (0 too) ends the run
            if code is None:
                code = self._check_ready(now)
            if code is None:
                code = self._reap()
            if code is not None:
                return code
            for svc in self.services.values():
                if svc.state == "backoff" and now >= svc.restart_at:
                    code = self._start(svc)
                    if code is not None:
                        return code
            if all(s.state == "exited" for s in self.services.values()):
                self.log.say("every service has exited")
                return 0
            try:
                kind, name, alive = self._events.get(timeout=TICK_S)
            except queue.Empty:
                continue
            code = self._handle(kind, name, alive)
            if code is not None:
                return code

    def _handle(self, kind: str, name: str, alive: bool) -> int | None:
        if kind == "signal":
            self.log.say(f"received {name}: stopping every service")
            return 128 + int(signal.Signals[name])
        # Token losses are not acted on (the process's exit is), and when the router
        # goes away every token goes with it: logging them would only be noise.
        if alive:
            self._live.add(name)
        else:
            self._live.discard(name)
        return None

    def _start_pending(self) -> int | None:
        for svc in self.services.values():
            if svc.state != "pending":
                continue
            deps = [self.services[d] for d in svc.spec.depends_on]
            dead = [d.name for d in deps if d.state == "exited"]
            if dead:
                return self._fail(f"cannot start {svc.name}: {', '.join(dead)} exited first")
            if all(d.state == "ready" for d in deps):
                code = self._start(svc)
                if code is not None:
                    return code
        return None

    def _check_ready(self, now: float) -> int | None:
        starting = [s for s in self.services.values() if s.state == "starting"]
        probe = now - self._last_probe >= PROBE_EVERY_S
        if probe:
            self._last_probe = now
        if probe and not self._watch.is_open and any(_token(s.spec) for s in starting):
            self._watch.try_open()
        for svc in starting:
            if self._is_ready(svc, probe):
                svc.state = "ready"
                if svc.spec.ready is None:
                    self.log.say(f"{svc.name} is up (started; no readiness check)")
                else:
                    self.log.say(
                        f"{svc.name} is live ({svc.spec.ready.describe(self.config.keys)})"
                    )
        late = [s for s in starting if s.state == "starting" and now > s.deadline]
        if late:
            return self._fail(self._not_ready_message(late))
        if not self._all_ready_said and all(s.state == "ready" for s in self.services.values()):
            self._all_ready_said = True
            self.log.say(f"all {len(self.services)} services are live")
        return None

    def _is_ready(self, svc: _Service, probe: bool) -> bool:
        ready = svc.spec.ready
        if ready is None:
            return True
        if ready.liveliness is not None:
            return ready.liveliness in self._live
        if not probe or ready.tcp is None:
            return False
        ep = parse_endpoint(ready.tcp)
        try:
            with socket.create_connection((ep.host, ep.port), timeout=PROBE_EVERY_S):
                return True
        except OSError:
            return False

    def _not_ready_message(self, late: list[_Service]) -> str:
        keys = self.config.keys

        def who(group: list[_Service]) -> str:
            return ", ".join(
                f"{s.name} ({s.spec.ready.describe(keys) if s.spec.ready else 'started'})"
                for s in group
            )

        timeout = max(s.spec.ready.timeout_s if s.spec.ready else 0.0 for s in late)
        msg = f"not live after {timeout:g} s: {who(late)}"
        others = [s for s in self.services.values() if s.state == "starting" and s not in late]
        if others:
            msg += f"; still starting: {who(others)}"
        live = [s.name for s in self.services.values() if s.state == "ready"]
        msg += f"; live: {', '.join(live) or 'none'}"
        if not self._watch.is_open and any(_token(s.spec) for s in late):
            msg += (
                f"; the supervisor cannot reach Zenoh at {', '.join(self.config.zenoh.connect)}"
                f" ({self._watch.last_error or 'not tried'})"
            )
        return msg

    # ------------------------------------------------------------------ processes
    def _start(self, svc: _Service) -> int | None:
        spec = svc.spec
        argv = (
            [self.python, "-m", "pvf.cli.main", *spec.command]
            if spec.command is not None
            else list(spec.program or ())
        )
        shown = "pvf " + shlex.join(spec.command) if spec.command else shlex.join(argv)
        token = _token(spec)
        if token is not None and token in self._live and svc.restarts == 0:
            self.log.say(
                f"warning: a {self.config.keys.alive(token)} token is live before {svc.name} "
                "started: another instance on this Zenoh network?",
                error=True,
            )
        env = {
            **os.environ,
            "PYTHONUNBUFFERED": "1",  # line by line through the pipes, unless overridden
            **self.config.env,
            **spec.env,
            "PVF_NAMESPACE": self.config.namespace,
        }
        try:
            popen = spawn(argv, env)
        except OSError as exc:  # not found, not executable: a restart would not help
            svc.state = "exited"
            message = f"cannot start {svc.name} ({argv[0]}): {exc}"
            if svc.spec.required:
                return self._fail(message)
            self.log.say(f"{message}; not required, carrying on", error=True)
            return None
        self.log.say(f"started {svc.name} (pid {popen.pid}): {shown}")  # before its output
        svc.popen = popen
        svc.pumps = [self.log.pump(svc.name, p) for p in (popen.stdout, popen.stderr) if p]
        svc.state = "starting"
        svc.deadline = time.monotonic() + (spec.ready.timeout_s if spec.ready else 0.0)
        return None

    def _reap(self) -> int | None:
        for svc in self.services.values():
            if svc.popen is None or not has_exited(svc.popen):
                continue
            code = reap(svc.popen)  # and whatever it left behind in its group
            self._drain(svc)
            svc.popen = None
            verdict = self._after_exit(svc, code)
            if verdict is not None:
                return verdict
        return None

    def _after_exit(self, svc: _Service, code: int) -> int | None:
        how = describe_exit(code)
        if svc.name == self.until:
            svc.state = "exited"
            self.log.say(f"{svc.name} exited ({how}); --until {svc.name}: stopping the others")
            return shell_code(code)
        policy = svc.spec.restart
        if policy.restarts_after(code) and svc.restarts < policy.max_restarts:
            svc.restarts += 1
            delay = policy.delay_s(svc.restarts)
            svc.state, svc.restart_at = "backoff", time.monotonic() + delay
            self.log.say(
                f"{svc.name} exited ({how}); restart {svc.restarts}/{policy.max_restarts} "
                f"in {delay:g} s ({policy.policy})",
                error=code != 0,
            )
            return None
        svc.state = "exited"
        if code == 0:
            self.log.say(f"{svc.name} exited ({how})")
            return None
        tried = f", after {svc.restarts} restart(s)" if svc.restarts else ""
        if svc.spec.required:
            return self._fail(f"required service {svc.name} failed ({how}{tried})")
        self.log.say(f"{svc.name} failed ({how}{tried}); not required, carrying on", error=True)
        return None

    def _fail(self, message: str) -> int:
        self.log.say(f"error: {message}; stopping every service", error=True)
        return 1

    def _drain(self, svc: _Service) -> None:
        for pump in svc.pumps:  # the child's last lines come before our verdict on it
            pump.join(timeout=2.0)
        svc.pumps = []

    # ------------------------------------------------------------------ stopping
    def _stop_all(self) -> None:
        kill_now = False
        for level in self.config.stop_levels():
            running = [
                (svc, svc.popen)
                for svc in (self.services[n] for n in level)
                if svc.popen is not None
            ]
            if not running:
                continue
            first = signal.SIGKILL if kill_now else signal.SIGTERM
            for svc, popen in running:
                self.log.say(f"stopping {svc.name} ({first.name} to process group {popen.pid})")
                signal_group(popen.pid, first)
            deadline = time.monotonic() + max(svc.spec.stop_grace_s for svc, _ in running)
            while not kill_now and not all(has_exited(p) for _, p in running):
                if time.monotonic() >= deadline:
                    break
                kill_now = self._second_signal()
            for svc, popen in running:
                if not has_exited(popen) and first != signal.SIGKILL:
                    why = (
                        "second signal"
                        if kill_now
                        else f"still running after {svc.spec.stop_grace_s:g} s"
                    )
                    self.log.say(f"{svc.name}: {why}: SIGKILL", error=True)
                    signal_group(popen.pid, signal.SIGKILL)
                code = reap(popen)
                self._drain(svc)
                self.log.say(f"{svc.name} stopped ({describe_exit(code)})")
                svc.popen, svc.state = None, "exited"

    def _second_signal(self) -> bool:
        try:
            kind, name, _ = self._events.get(timeout=0.02)
        except queue.Empty:
            return False
        if kind == "signal":
            self.log.say(f"received {name} again: killing every service", error=True)
            return True
        return False

    def _install_signals(self) -> dict[signal.Signals, _Handler]:
        if threading.current_thread() is not threading.main_thread():
            return {}  # only the main thread may (tests run us in threads)

        def on_signal(signum: int, frame: FrameType | None) -> None:
            self._events.put(("signal", signal.Signals(signum).name, False))

        return {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}


def _token(spec: ServiceSpec) -> str | None:
    return spec.ready.liveliness if spec.ready is not None else None
