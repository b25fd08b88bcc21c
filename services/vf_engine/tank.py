"""The energy tank in discrete time (SPEC §3.5), with the paper's law and no tank as baselines.

Our law (``TankLaw.PORT``) is an exact energy balance at the master's physical port. For
every master tick k the master reports the force it actually applied f_k, its position
x_k and the energy V_k of the spring it rendered with the command it used at that tick.
The tank is then

    T_{k+1} = min(T̄, T_k + V_k − V_{k+1} − f_kᵀ (x_{k+1} − x_k)),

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

Vec3 = NDArray[np.float64]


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


@dataclass(frozen=True)
class PortSample:
    """One master tick as reported by the master, in the master base frame.

    Attributes:
        x_m: Handle position (3,) in [m] at the tick.
        force_n: Fixture force (3,) in [N] applied from this tick to the next (zero-order hold).
        spring_energy_j: V of the rendered spring at x_m with the command in use, in [J].
        damping_power_w: Power the damper dissipated at this tick, ≥ 0, in [W].
        dt_s: Tick period in [s].
    """

    x_m: Vec3
    force_n: Vec3
    spring_energy_j: float
    damping_power_w: float
    dt_s: float


@dataclass
class TankStats:
    """Running totals, for telemetry and audits (all in [J] unless stated)."""

    port_work_j: float = 0.0  # Σ f_kᵀ Δx_k: energy the controller gave the master
    discarded_j: float = 0.0  # harvest thrown away above T̄ (φ = 0)
    underflows: int = 0  # ticks that ended with T < ε (must stay 0 for our law)
    min_energy_j: float = math.inf
    max_energy_j: float = -math.inf


@dataclass
class EnergyTank:
    """Discrete-time energy tank; see the module docstring for the laws.

    Feed it every master tick with :meth:`account` (in order, none skipped); ask
    :meth:`budget_j` before raising the spring energy; call :meth:`on_stiffness_change`
    when the stiffness changes (only the paper's law uses it).
    """

    params: TankParams = field(default_factory=TankParams)
    law: TankLaw = TankLaw.PORT
    energy_j: float = math.nan
    stats: TankStats = field(default_factory=TankStats)
    _last: PortSample | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if math.isnan(self.energy_j):
            p = self.params
            self.energy_j = p.upper_j if p.initial_j is None else p.initial_j
        if self.law is TankLaw.NONE:
            self.energy_j = 0.0
        self._observe()

    @property
    def last_sample(self) -> PortSample | None:
        """The newest master tick accounted, or ``None`` before the first."""
        return self._last

    def account(self, sample: PortSample) -> None:
        """Account one master tick (the work of the previous tick closes with this one)."""
        prev = self._last
        self._last = sample
        if prev is None:
            return
        work = float(prev.force_n @ (sample.x_m - prev.x_m))
        self.stats.port_work_j += work
        if self.law is TankLaw.PORT:
            self._add(prev.spring_energy_j - sample.spring_energy_j - work)
        elif self.law is TankLaw.PAPER:
            self._add(prev.damping_power_w * prev.dt_s)  # φ: harvest, capped at T̄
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
        if self.law is not TankLaw.NONE and self.energy_j < self.params.lower_j - 1e-12:
            s.underflows += 1
