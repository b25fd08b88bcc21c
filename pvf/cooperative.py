"""The in-process lockstep on one thread: every service steps in causal order, each tick.

With the shared session, Zenoh delivers an in-process sample synchronously on the
publisher's thread (:class:`pvf.node.Node`). So once the simulator has published tick k's
measurements, each service's inputs for tick k are already in its inboxes, and calling
the services' ``step`` in the order of the data flow (trocar sensor, master, slave, VF
engine) serves tick k completely before the simulator applies the commands. Nothing
waits on another thread: the run is deterministic by construction (inputs from outside
the process, such as ``pvf mode`` or ``pvf pedal``, land at whichever tick they arrive),
and the thread hand-offs and GIL transfers of the threaded system (a quarter of its wall
time per tick) are gone. The messages are the same, over the same Zenoh session, and
every subscriber outside the process (recorder, ``pvf status``, tests) sees the same
traffic.
"""

from __future__ import annotations

from collections.abc import Mapping

import zenoh

from hal.lifecycle import Lifecycle
from pvf.keys import Keys
from pvf.node import Node
from pvf.service import ServiceClass, Stepper

# The data flow of one tick: the sensor and the master read the simulator; the slave
# reads the simulator; the engine reads the master, slave and sensor states.
ORDER = ("trocar_sensor", "master", "slave", "vf_engine")


class CooperativeServices(Lifecycle):
    """The services of ``table`` on ``session``, stepped by :meth:`step` (lockstep only).

    Args:
        session: The shared session (borrowed: never closed here).
        keys: Key expressions.
        table: Service name (one of :data:`ORDER`) → its class and configuration.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        table: Mapping[str, tuple[ServiceClass, object]],
    ) -> None:
        self.session, self.keys = session, keys
        self.table = [table[name] for name in ORDER if name in table]
        self.nodes: list[Node] = []
        self.services: list[Stepper] = []

    def connect(self) -> None:
        """Open a node per service on the shared session, declare, announce."""
        try:
            for service, config in self.table:
                node = Node(service.NAME, None, self.keys, session=self.session, polled=True)
                node.connect()
                self.nodes.append(node)
                # Every input of a tick is in its inbox before the service steps: no
                # waiting (a missing one is handled as the threaded services handle a
                # timeout).
                self.services.append(service(node, config, True, 0.0))
                node.announce()
        except BaseException:
            self.close()
            raise

    def step(self) -> None:
        """Serve the tick whose measurements were just published.

        Each service steps until it has nothing due, so an inbox that ever held two due
        samples (it cannot by construction) would not stay a tick behind for the rest of
        the run.
        """
        for service in self.services:
            while service.step(0.0):
                pass

    def close(self) -> None:
        """Undeclare every node (the session stays open for its owner; idempotent)."""
        for node in self.nodes:
            node.close()
        self.nodes.clear()
        self.services.clear()
