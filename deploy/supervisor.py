"""Run a :class:`~deploy.config.ComposeConfig`: start in order, wait for readiness,
restart per policy, stop cleanly, and return the run's exit code.

Everything happens on the caller's (main) thread in one event loop; other threads only
copy log lines (:class:`~deploy.logmux.LogMux`) or forward liveliness changes and
signals into a :class:`queue.SimpleQueue` (whose ``put`` is safe in a signal handler).
Each service's state, process and readiness check are in :mod:`deploy.service_run`; the
signal handlers and the ordered stop in :mod:`deploy.stopping`.

Exit code: the ``until`` service's own code when it ends the run; 1 if a required
service failed or was not ready in time; ``128 + N`` when stopped by signal N; else 0.
"""

from __future__ import annotations

import math
import queue
import signal
import sys
import time
from typing import TextIO

from deploy.config import ComposeConfig
from deploy.liveliness import LivelinessWatch
from deploy.logmux import LogMux
from deploy.process import describe_exit, has_exited, reap, shell_code
from deploy.service_run import ServiceRun
from deploy.stopping import Events, install_signals, restore_signals, stop_all

__all__ = ["PROBE_EVERY_S", "TICK_S", "Supervisor"]

TICK_S = 0.05  # event-loop period: exits are polled, everything else is an event
PROBE_EVERY_S = 0.1  # zenoh session attempts and TCP readiness probes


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
        self.services = {n: ServiceRun(n, config.services[n]) for n in order}
        self.log = LogMux(out or sys.stdout, order, colour)
        self._events: Events = queue.SimpleQueue()
        self._live: set[str] = set()
        self._watch = LivelinessWatch(
            config.zenoh.connect, config.keys, lambda n, a: self._events.put(("live", n, a))
        )
        self._last_probe = -math.inf
        self._all_ready_said = False

    # ------------------------------------------------------------------ public
    def run(self) -> int:
        """Start everything, supervise until done, stop everything; the exit code."""
        old = install_signals(self._events)
        try:
            code = self._preflight()
            if code is None:
                code = self._loop()
        finally:
            self._watch.close()
            stop_all(self.services, self.config.stop_levels(), self._events, self.log)
            restore_signals(old)
        self.log.say(f"all stopped; exit code {code}")
        return code

    def _preflight(self) -> int | None:
        """Refuse to start beside a running system: if a router already answers where
        the services will connect and any of their tokens is live there, our router could
        not bind (its port is taken) and the others would join that system (two masters
        on one MTM). Nothing answering is the usual case: our own router starts first."""
        if not self._watch.try_open():
            return None
        ours = {s.token for s in self.services.values() if s.token is not None}
        clash = sorted(ours & self._watch.live_now())
        if not clash:
            return None
        where = ", ".join(self.config.zenoh.connect)
        return self._fail(
            f"{', '.join(clash)} already live at {where}: another passive-vf system runs "
            "there; stop it or choose another port (--port, --set PORT=...)"
        )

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
        if probe and not self._watch.is_open and any(s.token for s in starting):
            self._watch.try_open()
        for svc in starting:
            if svc.is_ready(self._live, probe, PROBE_EVERY_S):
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

    def _not_ready_message(self, late: list[ServiceRun]) -> str:
        keys = self.config.keys

        def who(group: list[ServiceRun]) -> str:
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
        if not self._watch.is_open and any(s.token for s in late):
            msg += (
                f"; the supervisor cannot reach Zenoh at {', '.join(self.config.zenoh.connect)}"
                f" ({self._watch.last_error or 'not tried'})"
            )
        return msg

    # ------------------------------------------------------------------ processes
    def _start(self, svc: ServiceRun) -> int | None:
        argv, shown = svc.command_line(self.python)
        token = svc.token
        if token is not None and token in self._live and svc.restarts == 0:
            self.log.say(
                f"warning: a {self.config.keys.alive(token)} token is live before {svc.name} "
                "started: another instance on this Zenoh network?",
                error=True,
            )
        try:
            svc.launch(argv, shown, self.config, self.log)
        except OSError as exc:  # not found, not executable: a restart would not help
            svc.state = "exited"
            message = f"cannot start {svc.name} ({argv[0]}): {exc}"
            if svc.spec.required:
                return self._fail(message)
            self.log.say(f"{message}; not required, carrying on", error=True)
            return None
        return None

    def _reap(self) -> int | None:
        for svc in self.services.values():
            if svc.popen is None or not has_exited(svc.popen):
                continue
            code = reap(svc.popen)  # and whatever it left behind in its group
            svc.drain()
            svc.popen = None
            verdict = self._after_exit(svc, code)
            if verdict is not None:
                return verdict
        return None

    def _after_exit(self, svc: ServiceRun, code: int) -> int | None:
        how = describe_exit(code)
        if svc.name == self.until:
            svc.state = "exited"
            self.log.say(f"{svc.name} exited ({how}); --until {svc.name}: stopping the others")
            return shell_code(code)
        policy = svc.spec.restart
        failed = code != 0 or not svc.spec.one_shot  # (the supervisor did not stop it)
        if policy.restarts_after(failed) and svc.restarts < policy.max_restarts:
            svc.restarts += 1
            delay = policy.delay_s(svc.restarts)
            svc.state, svc.restart_at = "backoff", time.monotonic() + delay
            self.log.say(
                f"{svc.name} exited ({how}); restart {svc.restarts}/{policy.max_restarts} "
                f"in {delay:g} s ({policy.policy})",
                error=failed,
            )
            return None
        svc.state = "exited"
        if not failed:
            self.log.say(f"{svc.name} exited ({how})")
            return None
        tried = f", after {svc.restarts} restart(s)" if svc.restarts else ""
        what = "failed" if code != 0 else "stopped unasked"
        if svc.spec.required:
            return self._fail(f"required service {svc.name} {what} ({how}{tried})")
        self.log.say(f"{svc.name} {what} ({how}{tried}); not required, carrying on", error=True)
        return None

    def _fail(self, message: str) -> int:
        self.log.say(f"error: {message}; stopping every service", error=True)
        return 1
