"""A service: its loop body on a node, run in a thread of its own or stepped by others.

Every service (``services/*/node.py``) is a class built as ``Service(node, config,
lockstep, wait_s)`` that declares its inboxes and publishers on the node and serves one
tick per :meth:`Stepper.step`. :func:`run_service` runs one in the calling thread until
stopped (``pvf master``, the processes of ``deploy/``, the threaded in-process system);
the one-thread lockstep (:mod:`pvf.cooperative`) steps them itself, in causal order.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any, Protocol, runtime_checkable

import zenoh

from pvf.keys import Keys
from pvf.node import Node
from pvf.zenoh_session import ZenohSettings


class Stepper(Protocol):
    """A service's loop body: :meth:`step` serves what is due, waiting up to ``wait_s``
    [s] for its trigger, and says whether it served anything."""

    def step(self, wait_s: float) -> bool: ...


@runtime_checkable
class StopsCleanly(Protocol):
    """A service that leaves its device safe when it stops: :meth:`on_stop` runs once,
    after its last step (the master: no fixture torque left for the arm to hold), when
    the service runs its own loop (:func:`serve`: a process, or a thread per service).
    The cooperative lockstep (:mod:`pvf.cooperative`) does not call it: there the
    simulator the services drive stops with them."""

    def on_stop(self) -> None: ...


class ServiceClass(Protocol):
    """A service's class: its name (node, liveliness token) and its constructor.

    ``lockstep``: take its inputs in order and wait for each tick's (deterministic runs);
    ``wait_s``: lockstep: how long to wait for a tick's other inputs, in [s].
    """

    NAME: str

    def __call__(self, node: Node, config: Any, lockstep: bool, wait_s: float) -> Stepper: ...


def serve(
    node: Node,
    service: Stepper,
    stop: threading.Event,
    ready: threading.Event | None = None,
    wait_s: float = 0.1,
) -> None:
    """Announce ``node``, signal ``ready``, and step ``service`` until ``stop`` is set."""
    node.announce()
    if ready is not None:
        ready.set()
    try:
        while not stop.is_set():
            service.step(wait_s)
    except BaseException:
        if isinstance(service, StopsCleanly):
            with contextlib.suppress(Exception):  # the step's error is the one to report
                service.on_stop()
        raise
    if isinstance(service, StopsCleanly):
        service.on_stop()


def run_service(
    service: ServiceClass,
    settings: ZenohSettings | None,
    keys: Keys,
    stop: threading.Event,
    config: object = None,
    lockstep: bool = False,
    ready: threading.Event | None = None,
    session: zenoh.Session | None = None,
    wait_s: float = 2.0,
) -> None:
    """Serve ``service`` until ``stop`` is set, on ``session`` if given (borrowed), else
    on its own session from ``settings``."""
    # Lockstep: samples in the order sent, across subscribers (pvf.node.Node, ordered).
    with Node(service.NAME, settings, keys, session=session, ordered=lockstep) as node:
        serve(node, service(node, config, lockstep, wait_s), stop, ready)
