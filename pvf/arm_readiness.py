"""Whether an arm takes a service's commands, from its CRTK operating state (events).

The master (MTM) and the slave (PSM) command their arm only while it is ENABLED, homed
and not busy, once a state is heard. A state never heard counts as ready: the dVRK
publishes it on change, so a service started after the arm was enabled (the usual order)
would otherwise never command it, and in lockstep every tick without a command stalls
the simulator (review finding).
"""

from __future__ import annotations

import logging

from hal.crtk.data import OperatingStateData, takes_commands
from pvf.inbox import Inbox
from pvf.node import EventWindow


class ArmReadiness:
    """One arm's readiness, tick by tick.

    Args:
        inbox: The arm's ``operating_state`` inbox (FIFO, stamped).
        events: How its events are taken against the loop's clock (:func:`event_window`).
        required: False: the state is ignored (always ready).
        arm: The arm's name, for the log.
        log: Where a change to "not ready" is said.

    Attributes:
        ready: The answer of the last :meth:`update` (telemetry: ``arm_ready``).
    """

    def __init__(
        self,
        inbox: Inbox[OperatingStateData],
        events: EventWindow,
        required: bool,
        arm: str,
        log: logging.Logger,
    ) -> None:
        self.inbox, self.events, self.required = inbox, events, required
        self.arm, self.log = arm, log
        self.ready = True

    def update(self, t_s: float) -> bool:
        """Whether the arm's state (the newest stamped at or before ``t_s`` [s]) lets it be
        commanded now; a change to "not ready" is logged once. A not-ready state taken
        with a later ready one in one tick (a stalled loop) counts for this tick: the arm
        may have moved meanwhile (homing, its own clutch), and the service settles on
        where it is (review finding: the old hold setpoint, 0.3 rad off, was commanded in
        one step)."""
        st = self.inbox.poll_through(t_s, *self.events, latch=_not_ready)
        ready = st is None or not self.required or takes_commands(st)
        if st is not None and self.ready and not ready:
            self.log.warning(
                "%s not ready (%s, homed %s, busy %s): not commanding it",
                self.arm, st.state, st.is_homed, st.is_busy,
            )  # fmt: skip
        self.ready = ready
        return ready


def _not_ready(state: OperatingStateData) -> bool:
    return not takes_commands(state)
