"""When a 1 kHz loop publishes its state for the 200 Hz VF engine.

Lockstep: on every :data:`pvf.node.STATE_PERIOD_TICKS`-th tick of the simulated clock
(:func:`pvf.node.on_state_tick`), the ticks at which the engine waits for the states. In
real time the sample stamps are the device's (a real sensor or arm at its own rate and
phase, with jitter): a state goes out with the first sample at or after each period
boundary, so the rate is the VF rate whatever the input's; a rule keyed on exact ticks
would publish at some other rate, or never (a 200 Hz sensor whose stamps fall 2 ms after
the boundaries), and the engine's watchdog would see the stream as dead.
"""

from __future__ import annotations

from pvf.node import STATE_PERIOD_TICKS, TICK_S, on_state_tick

NS_PER_S = 1_000_000_000


class StatePacer:
    """Decides, sample by sample, whether a state is due.

    Args:
        lockstep: Keyed on the simulated ticks (deterministic runs) rather than on the
            period boundaries of the sample clock.
        period_s: Real time: the state period in [s].
    """

    def __init__(self, lockstep: bool, period_s: float = STATE_PERIOD_TICKS * TICK_S) -> None:
        self.lockstep = lockstep
        self._period_ns = round(period_s * NS_PER_S)
        self._next_ns: int | None = None  # the next boundary a state is due at [ns]

    def due(self, t_s: float) -> bool:
        """Whether the sample at ``t_s`` [s] carries a state out (call once per sample)."""
        if self.lockstep:
            return on_state_tick(t_s)
        ns = round(t_s * NS_PER_S)
        nxt = self._next_ns
        # Within the current period: not yet. Before it: the clock went back (a restart),
        # so the pacing starts again from this sample.
        if nxt is not None and nxt - self._period_ns <= ns < nxt:
            return False
        self._next_ns = (ns // self._period_ns + 1) * self._period_ns
        return True
