"""The energy tank in discrete time (SPEC §3.5), with the paper's law and no tank as baselines.

Our law (``TankLaw.PORT``) is an exact energy balance at the master's physical port. The
master meters every tick k (:mod:`services.vf_engine.port`): the force it actually applied
f_k, its position x_k and the energy V_k of the spring it rendered with the command it used
at that tick. Between two reports a and b the tank is then

    T_b = min(T̄, T_a + V_a − V_b − Σ_{a≤k<b} f_kᵀ (x_{k+1} − x_k)),

so the storage S = V + T obeys S_{k+1} ≤ S_k − f_kᵀ Δx_k by construction, whatever the
engine does to the stiffness or the fixture pose in between (the energy they inject shows
up in V_{k+1}). Passivity then rests on keeping T ≥ ε, which the engine does by checking
:meth:`EnergyTank.budget_j` before it commits a change that would raise V.

The paper's law (``TankLaw.PAPER``, eqs. (26), (31)) integrates Ṫ = φ x̃̇ᵀD x̃̇ − γ ½ x̃ᵀ K̇ x̃,
i.e. it harvests damper dissipation and pays only for stiffness changes; it ignores
fixture motion. ``TankLaw.NONE`` tracks the desired stiffness with no check at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.errors import InvalidInputError
from services.vf_engine.port import PortReport, PortSample

Vec3 = NDArray[np.float64]


class Report(StrEnum):
    """What a port report was to the tank (:meth:`EnergyTank.account`)."""

    FIRST = "first"  # the baseline: nothing accounted yet
    NEW = "new"  # accounted from the previous one
    STALE = "stale"  # not newer than the last one: ignored
    RESTART = "restart"  # another meter (the master restarted): the new baseline


class TankLaw(StrEnum):
    """Which energy-tank law gates the fixture changes."""

    PORT = "port"  # this product: exact balance at the physical port
    PAPER = "paper"  # Selvaggio et al. (26), (31): stiffness changes only
    NONE = "none"  # no passivity check


@dataclass(frozen=True)
class TankParams:
    """Tank thresholds (SPEC §4), in [J].

    Attributes:
        upper_j: T̄, no harvesting above it (paper: 0.01).
        lower_j: ε, no non-passive change below it (paper: 0.002).
        initial_j: T_0; ``None`` starts full at T̄.
    """

    upper_j: float = 0.01
    lower_j: float = 0.002
    initial_j: float | None = None

    def __post_init__(self) -> None:
        if not (0.0 < self.lower_j < self.upper_j and math.isfinite(self.upper_j)):
            raise InvalidInputError(
                f"tank thresholds must satisfy 0 < lower_j < upper_j < inf, "
                f"got lower_j={self.lower_j}, upper_j={self.upper_j}"
            )
        if self.initial_j is not None and not self.lower_j <= self.initial_j <= self.upper_j:
            raise InvalidInputError(
                f"initial_j = {self.initial_j} is out of range; valid: "
                f"[{self.lower_j}, {self.upper_j}]"
            )


@dataclass
class TankStats:
    """Running totals, for telemetry and audits (all in [J] unless stated)."""

    port_work_j: float = 0.0  # Σ f_kᵀ Δx_k: energy the controller gave the master
    discarded_j: float = 0.0  # harvest thrown away above T̄ (φ = 0)
    underflows: int = 0  # ticks (reports) with T < ε at some point (must stay 0 for our law)
    restarts: int = 0  # reports whose tick count went backwards (the master restarted)
    min_energy_j: float = math.inf
    max_energy_j: float = -math.inf


@dataclass
class EnergyTank:
    """Discrete-time energy tank; see the module docstring for the laws.

    Feed it the master's port reports with :meth:`account` (newest wins; a dropped one
    loses nothing, as reports carry running sums); ask
    :meth:`budget_j` before raising the spring energy; call :meth:`on_stiffness_change`
    when the stiffness changes (only the paper's law uses it).
    """

    params: TankParams = field(default_factory=TankParams)
    law: TankLaw = TankLaw.PORT
    energy_j: float = math.nan
    stats: TankStats = field(default_factory=TankStats)
    _last: PortReport | None = field(default=None, init=False, repr=False)
    # Set by inherit() before the first report: the spring rendered then was paid for.
    _spring_paid: bool = field(default=False, init=False, repr=False)
    # Whether an underflow was counted since the last new report: a tick accounts its
    # report and, with the paper's law, pays for a stiffness change, and counting each
    # gave two underflows a tick (review finding: 298 ticks below ε reported as 592).
    _under_counted: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        if math.isnan(self.energy_j):
            p = self.params
            self.energy_j = p.upper_j if p.initial_j is None else p.initial_j
        if self.law is TankLaw.NONE:
            self.energy_j = 0.0
        self._observe()

    @property
    def last_report(self) -> PortReport | None:
        """The newest port report accounted, or ``None`` before the first."""
        return self._last

    def account(self, report: PortReport) -> Report:
        """Account the master's port from the previous report to ``report``; say what
        ``report`` was.

        Reports that are not newer than the last one (duplicates, reordering) are ignored.
        """
        prev = self._last
        self._under_counted = False  # a report a tick: the tick's underflow, once
        if prev is None or _restarted(prev, report):
            # Nothing is known of the port before (or in between), and differences of
            # sums from two meters mean nothing: the new report is the baseline. A spring
            # already loaded there is energy the storage did not hold until now: the tank
            # pays for it, else it would be credited when the spring relaxes.
            # Not when this tank goes on from a predecessor's (inherit(), before its first
            # report): that one is net of the spring its last command renders, so charging
            # it again left a tank below ε, even below 0 (review finding: −6 mJ).
            paid = prev is None and self._spring_paid
            if self.law is TankLaw.PORT and report.spring_energy_j > 0.0 and not paid:
                self._add(-report.spring_energy_j)
                self._observe()
            self._last = report
            if prev is None:
                return Report.FIRST
            self.stats.restarts += 1
            return Report.RESTART
        if report.ticks <= prev.ticks:
            return Report.STALE  # a duplicate, or an older report of the same meter
        self._last = report
        work = report.work_j - prev.work_j
        self.stats.port_work_j += work
        if self.law is TankLaw.PORT:
            self._add(prev.spring_energy_j - report.spring_energy_j - work)
        elif self.law is TankLaw.PAPER:
            self._add(report.dissipated_j - prev.dissipated_j)  # φ: harvest, capped at T̄
        self._observe()
        return Report.NEW

    def inherit(self, predecessor_j: float) -> None:
        """Go on from the tank of the engine this one replaces, ``predecessor_j`` [J]: never
        above what this tank holds, nor below ε. A restart then gives the fixture nothing
        it never took in, where a full tank gave up to T̄ − ε. (A tank at ε with zero
        stiffness refills through the charging damper, charging.py; before
        it, the floor here was ε + 0.05 mJ, a gift, so that the fixture could come back.)

        Call it before the first report: ``predecessor_j`` is net of the spring the
        predecessor's last command renders (its committed tank), so the spring the master
        reports first is not charged again. A spring its stale command renders since then
        only fades (the master's watchdog), which the port law would credit: going on
        from ``predecessor_j`` is the conservative side."""
        self._inherit(predecessor_j)
        self._spring_paid = self._last is None

    def inherit_lost(self) -> None:
        """Go on from a predecessor whose tank is lost (the master restarted too): as
        :meth:`inherit` from nothing, i.e. at its floor, never full; a spring the first
        report shows is charged (nobody is known to have paid for it)."""
        self._inherit(0.0)

    def _inherit(self, predecessor_j: float) -> None:
        if self.law is TankLaw.NONE:
            return
        self.energy_j = min(self.energy_j, max(predecessor_j, self.params.lower_j))
        self._observe()

    def on_stiffness_change(self, quad_form_j_per_n_per_m: float, delta_k_n_per_m: float) -> None:
        """Paper's law only: pay γ ½ x̃ᵀ ΔK x̃ for a stiffness change ΔK = Δk P.

        Args:
            quad_form_j_per_n_per_m: ½ ‖P x̃‖² at the change, in [m²] (= [J/(N/m)]).
            delta_k_n_per_m: Δk in [N/m].
        """
        if self.law is not TankLaw.PAPER:
            return
        cost = quad_form_j_per_n_per_m * delta_k_n_per_m
        if delta_k_n_per_m < 0.0 and self.energy_j > self.params.upper_j:
            return  # γ = φ = 0: released energy is not stored above T̄
        self._add(-cost)
        self._observe()

    def budget_j(self, reserve_j: float = 0.0) -> float:
        """Energy in [J] the engine may add to the spring now without passing ε.

        ``inf`` for the laws that do not gate it (none; paper for fixture motion is
        handled by :meth:`stiffness_increase_allowed`).
        """
        if self.law is TankLaw.PORT:
            return self.energy_j - self.params.lower_j - reserve_j
        return math.inf

    def stiffness_increase_allowed(self) -> bool:
        """Paper's α of (31): no stiffness increase once T ≤ ε (always true otherwise)."""
        if self.law is TankLaw.PAPER:
            return self.energy_j > self.params.lower_j
        return True

    def _add(self, delta_j: float) -> None:
        t = self.energy_j + delta_j
        if t > self.params.upper_j:
            self.stats.discarded_j += t - self.params.upper_j
            t = self.params.upper_j
        self.energy_j = t

    def _observe(self) -> None:
        s = self.stats
        s.min_energy_j = min(s.min_energy_j, self.energy_j)
        s.max_energy_j = max(s.max_energy_j, self.energy_j)
        below = self.law is not TankLaw.NONE and self.energy_j < self.params.lower_j - 1e-12
        if below and not self._under_counted:
            s.underflows += 1
            self._under_counted = True


__all__ = [
    "EnergyTank",
    "PortReport",
    "PortSample",
    "Report",
    "TankLaw",
    "TankParams",
    "TankStats",
]


def _restarted(prev: PortReport, report: PortReport) -> bool:
    """Whether ``report`` comes from another meter than ``prev`` (the master restarted).

    By the meter's id; a master that sends none (id 0) is judged by its tick count going
    back, which misses a restarted meter already past the last count seen.
    """
    if report.meter_id != prev.meter_id:
        return True
    return report.meter_id == 0 and report.ticks < prev.ticks
