"""Stopping the supervised services: SIGINT/SIGTERM/SIGHUP handlers that only queue an event for
the supervisor's loop, and the stop itself, group by group with dependents first: SIGTERM
to each process group, SIGKILL after the service's grace period, or at once when a second
signal arrives meanwhile.
"""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Callable, Mapping
from types import FrameType
from typing import Any, TypeAlias

from deploy.logmux import LogMux
from deploy.process import describe_exit, has_exited, reap, signal_group
from deploy.service_run import ServiceRun

# (kind, name, alive): ("live", service token, appeared?) or ("signal", signal name, False)
Event: TypeAlias = tuple[str, str, bool]
Events: TypeAlias = queue.SimpleQueue[Event]
Handler: TypeAlias = Callable[[int, FrameType | None], Any] | int | None


def install_signals(events: Events) -> dict[signal.Signals, Handler]:
    """Route SIGINT, SIGTERM and SIGHUP (a closed terminal, a dropped ssh) into ``events``;
    the previous handlers, to restore. SIGHUP's default ended the supervisor at once, and
    its children all got SIGTERM together (their parent-death signal), the simulator with
    the master: no orderly stop, dependents first (review finding)."""
    if threading.current_thread() is not threading.main_thread():
        return {}  # only the main thread may (tests run us in threads)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        events.put(("signal", signal.Signals(signum).name, False))

    stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    return {s: signal.signal(s, on_signal) for s in stops}


def restore_signals(old: dict[signal.Signals, Handler]) -> None:
    """Put back the handlers :func:`install_signals` replaced."""
    for signum, handler in old.items():
        signal.signal(signum, handler)


def stop_all(
    services: Mapping[str, ServiceRun], levels: list[list[str]], events: Events, log: LogMux
) -> None:
    """Stop every running service, one group of ``levels`` after the other, and reap it.

    A group gets SIGTERM, then SIGKILL for whoever still runs after the longest grace
    period in it [s]; a signal in ``events`` meanwhile makes it (and every later group)
    SIGKILL at once. Other events read meanwhile are dropped: the run is over.
    """
    kill_now = False
    for level in levels:
        running = [
            (svc, svc.popen) for svc in (services[n] for n in level) if svc.popen is not None
        ]
        if not running:
            continue
        first = signal.SIGKILL if kill_now else signal.SIGTERM
        for svc, popen in running:
            log.say(f"stopping {svc.name} ({first.name} to process group {popen.pid})")
            signal_group(popen.pid, first)
        deadline = time.monotonic() + max(svc.spec.stop_grace_s for svc, _ in running)
        while not kill_now and not all(has_exited(p) for _, p in running):
            if time.monotonic() >= deadline:
                break
            kill_now = _second_signal(events, log)
        for svc, popen in running:
            if not has_exited(popen) and first != signal.SIGKILL:
                why = (
                    "second signal"
                    if kill_now
                    else f"still running after {svc.spec.stop_grace_s:g} s"
                )
                log.say(f"{svc.name}: {why}: SIGKILL", error=True)
                signal_group(popen.pid, signal.SIGKILL)
            code = reap(popen)
            svc.drain()
            log.say(f"{svc.name} stopped ({describe_exit(code)})")
            svc.popen, svc.state = None, "exited"


def _second_signal(events: Events, log: LogMux) -> bool:
    """Wait up to 20 ms for an event; whether it was a signal."""
    try:
        kind, name, _ = events.get(timeout=0.02)
    except queue.Empty:
        return False
    if kind == "signal":
        log.say(f"received {name} again: killing every service", error=True)
        return True
    return False
