"""The tank's charging damper: when a command may ask for it, and when it must stop.

The port law fills the tank only with what the port dissipates, and a critical damper
2 sqrt(m k) vanishes with k: a tank at ε with zero stiffness could never pay for the first
N/m. While the tank holds the stiffness, a command therefore asks for at least a small
damping on the constrained axes (render.command_damping), which the surgeon's own motion
turns into tank energy.

A damper is passive in continuous time only. Rendered at 1 kHz from a measured velocity
(zero-order hold), it does net work on the hand when that velocity is mostly noise, and
no tank gates it: left on, it drained the tank below ε and on below zero (review finding:
−1.05 mJ in 6 s, the hand still, 10 µm of position noise under a finite-difference
velocity). So the floor stops for the rest of a hold as soon as the tank falls while the
stiffness did not rise (a rise is the gate's own spending, which it bounds). A hold begun
at ε can then dip below it by what one or two ticks of such a damper drain (µJ); the
underflow is counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# A fall of the tank below this [J] is round-off or the spring's zero-order-hold slop.
DRAIN_TOLERANCE_J = 1e-9


@dataclass
class ChargingDamper:
    """The floor of one engine, tick by tick.

    Attributes:
        floor_n_s_per_m: Damping asked for while charging, in [N s/m]; 0: never.
        lower_j: The tank's ε, in [J]: below it the floor is never asked for.
        stops: Holds in which the floor was stopped because the tank drained.
    """

    floor_n_s_per_m: float
    lower_j: float
    stops: int = 0
    _tank_on_j: float | None = field(default=None, init=False, repr=False)
    _stopped: bool = field(default=False, init=False, repr=False)
    _k_prev: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False)

    def floor(self, held: bool, tank_j: float, k_n_per_m: float) -> float:
        """The least damping [N s/m] this tick's command asks for: the floor while the tank
        ``held`` the stiffness (``k_n_per_m``, commanded now) and has not drained under it,
        else 0. ``tank_j`` [J]: the tank after this tick's report."""
        k1, k2 = self._k_prev
        self._k_prev = (k_n_per_m, k1)
        if not held or self.floor_n_s_per_m == 0.0:
            self._tank_on_j, self._stopped = None, False
            return 0.0
        # The tank reflects commands one or two ticks old: no rise over the last three.
        steady = k_n_per_m <= k1 <= k2
        last = self._tank_on_j
        if not self._stopped and steady and last is not None and tank_j < last - DRAIN_TOLERANCE_J:
            self._stopped = True
            self.stops += 1
        if self._stopped or tank_j < self.lower_j:
            self._tank_on_j = None
            return 0.0
        self._tank_on_j = tank_j
        return self.floor_n_s_per_m
