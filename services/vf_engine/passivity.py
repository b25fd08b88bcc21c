"""Audit of the passivity inequality of SPEC §3.5 from what the master actually applied.

    margin_n = S_0 − S_n − Σ_{k<n} f_kᵀ (x_{k+1} − x_k) ≥ 0,    S = V + T

The ledger recomputes the port work from the raw master samples itself; it trusts the
tank only for T, so a tank that mis-accounts shows up as a negative margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from services.vf_engine.port import PortSample


@dataclass
class PassivityLedger:
    """Running passivity margin; feed every master sample, close at each VF tick."""

    work_j: float = 0.0
    storage_0_j: float = math.nan
    margin_min_j: float = math.inf
    margin_last_j: float = math.nan
    _last: PortSample | None = field(default=None, init=False, repr=False)
    _t0_j: float = field(default=math.nan, init=False, repr=False)

    def start(self, tank_energy_j: float) -> None:
        """Declare the tank energy T_0 before the first sample."""
        self._t0_j = tank_energy_j

    def add(self, sample: PortSample) -> None:
        """One master tick, in order."""
        if self._last is None:
            t0 = 0.0 if math.isnan(self._t0_j) else self._t0_j
            self.storage_0_j = sample.spring_energy_j + t0
        else:
            self.work_j += float(self._last.force_n @ (sample.x_m - self._last.x_m))
        self._last = sample

    def close(self, tank_energy_j: float) -> float:
        """Margin in [J] after the samples so far, given the tank's T for the same instant."""
        if self._last is None:
            return math.nan
        storage = self._last.spring_energy_j + tank_energy_j
        margin = self.storage_0_j - storage - self.work_j
        self.margin_last_j = margin
        self.margin_min_j = min(self.margin_min_j, margin)
        return margin
