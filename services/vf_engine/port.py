"""Energy metering at the master's physical port, where passivity is judged (SPEC §3.5).

The master feeds a :class:`PortMeter` every 1 kHz tick with the force it actually applied
and where the handle went; the meter keeps running sums. Its :class:`PortReport` carries
those sums, so the tank (at 200 Hz, over a lossy network) needs only the newest report:
nothing is lost if intermediate reports are dropped, and the work is still exactly
Σ f_kᵀ (x_{k+1} − x_k) over every tick.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Vec3 = NDArray[np.float64]


class PortSample(NamedTuple):
    """One master tick, master base frame.

    Attributes:
        x_m: Handle position (3,) in [m] at the tick.
        force_n: Fixture force (3,) in [N] applied from this tick to the next (zero-order hold).
        spring_energy_j: V of the rendered spring at ``x_m`` with the command in use, in [J].
        damping_power_w: Power the damper dissipated at this tick, ≥ 0, in [W].
        dt_s: Tick period in [s].
    """

    x_m: Vec3
    force_n: Vec3
    spring_energy_j: float
    damping_power_w: float
    dt_s: float


class PortReport(NamedTuple):
    """Running totals at the newest tick.

    Attributes:
        ticks: Master ticks metered so far.
        x_m: Newest handle position (3,) in [m].
        spring_energy_j: V at the newest tick, in [J].
        work_j: Σ f_kᵀ (x_{k+1} − x_k) up to the newest tick: energy the fixture gave the
            master (negative when the operator works against it), in [J].
        dissipated_j: Σ damping power · dt, in [J] (used by the paper's tank law only).
        meter_id: Which meter the sums come from (random per :class:`PortMeter`): a
            restarted master's sums start again from zero, and its tick count alone may
            already be past the last one the tank saw.
    """

    ticks: int
    x_m: Vec3
    spring_energy_j: float
    work_j: float
    dissipated_j: float
    meter_id: int = 0


@dataclass
class PortMeter:
    """Accumulates the port work from consecutive :class:`PortSample` s."""

    _last: PortSample | None = field(default=None, init=False, repr=False)
    _ticks: int = field(default=0, init=False, repr=False)
    _work_j: float = field(default=0.0, init=False, repr=False)
    _dissipated_j: float = field(default=0.0, init=False, repr=False)
    meter_id: int = field(default_factory=lambda: secrets.randbits(62) + 1)

    def add(self, sample: PortSample) -> PortReport:
        """Meter one tick and return the report as of this tick."""
        prev = self._last
        if prev is not None:
            self._work_j += float(prev.force_n @ (sample.x_m - prev.x_m))
            # The damper acted with prev's power over the interval ending now (sample.dt_s).
            self._dissipated_j += prev.damping_power_w * sample.dt_s
        self._last = sample
        self._ticks += 1
        return PortReport(
            self._ticks,
            sample.x_m,
            sample.spring_energy_j,
            self._work_j,
            self._dissipated_j,
            self.meter_id,
        )
