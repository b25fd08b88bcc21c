"""The scripted surgeon's part of a scenario: hand impedance, tremor, wander and the plan.

The plan is a list of timed waypoints of the hand's target for the MTM handle (tool point,
MTM base frame); a waypoint may also carry pedal and operator-presence events, which take
effect at its time. Defaults follow the human-arm literature (endpoint stiffness of a
relaxed grasp 200–400 N/m, damping 5–15 N s/m; physiological tremor 8–12 Hz, ~0.1 mm).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from hal.interfaces import PedalState
from hal.mujoco.fields import Frozen, HandCoordinate, Real, Time


class Waypoint(Frozen):
    """Target of the hand at t_s [s] (in [0, 3600]): position_m (3,) in [m], MTM base frame,
    each in [−1, 1]. Optional events at t_s: coag / clutch pedal ("pressed", "released",
    "tap"), operator_present (head in the console), grasp (hand on the handle; a released
    handle gets no hand force), wander_gain in [0, 5] (the lateral wander's amplitude from
    here on, relative to the scenario's: < 1 while the surgeon traces a path carefully)."""

    t_s: Time
    position_m: tuple[HandCoordinate, HandCoordinate, HandCoordinate]
    coag: PedalState | None = None
    clutch: PedalState | None = None
    operator_present: bool | None = None
    grasp: bool | None = None
    wander_gain: float | None = Field(None, ge=0.0, le=5.0)


class TremorSetup(Frozen):
    """Physiological tremor: per axis a sinusoid of amplitude_m in [0, 5 mm] at a frequency
    drawn (from the scenario seed) in [frequency_min_hz, frequency_max_hz] ⊂ [1, 30] Hz,
    added to the hand's equilibrium point."""

    frequency_min_hz: Real = Field(8.0, ge=1.0, le=30.0)
    frequency_max_hz: Real = Field(12.0, ge=1.0, le=30.0)
    amplitude_m: Real = Field(1e-4, ge=0.0, le=5e-3)

    @model_validator(mode="after")
    def _band(self) -> TremorSetup:
        if self.frequency_min_hz > self.frequency_max_hz:
            raise ValueError(
                f"frequency_min_hz ({self.frequency_min_hz}) must be <= frequency_max_hz "
                f"({self.frequency_max_hz})"
            )
        return self


class WanderSetup(Frozen):
    """Slow lateral wander of the hand's equilibrium, perpendicular to the current planned
    segment: amplitude_m in [0, 5 cm] per axis, at frequencies drawn in
    [0.5, 1.5] · frequency_hz, frequency_hz in (0, 2] Hz."""

    amplitude_m: Real = Field(2e-3, ge=0.0, le=0.05)
    frequency_hz: Real = Field(0.15, gt=0.0, le=2.0)


class SurgeonSetup(Frozen):
    """Hand impedance on the MTM handle and the plan.

    stiffness_n_per_m in [10, 2000], damping_n_s_per_m in [0, 100]: hand endpoint impedance
      (isotropic) toward the planned target.
    max_force_n in (0, 50]: the hand never pushes harder than this.
    interpolation: "min_jerk" (rest at every waypoint, human-like) or "linear".
    operator_present_at_start, grasp_at_start: states before the first event.
    plan: waypoints with strictly increasing t_s (at least one). Before the first waypoint the
      target is the first; after the last, the last.
    """

    stiffness_n_per_m: Real = Field(300.0, ge=10.0, le=2000.0)
    damping_n_s_per_m: Real = Field(10.0, ge=0.0, le=100.0)
    max_force_n: Real = Field(20.0, gt=0.0, le=50.0)
    tremor: TremorSetup = TremorSetup()
    wander: WanderSetup = WanderSetup()
    interpolation: Literal["min_jerk", "linear"] = "min_jerk"
    operator_present_at_start: bool = True
    grasp_at_start: bool = True
    plan: Annotated[tuple[Waypoint, ...], Field(min_length=1)]

    @model_validator(mode="after")
    def _ordered(self) -> SurgeonSetup:
        times = [w.t_s for w in self.plan]
        for k in range(1, len(times)):
            if not times[k] > times[k - 1]:
                raise ValueError(
                    f"plan[{k}].t_s ({times[k]}) must be > plan[{k - 1}].t_s ({times[k - 1]}): "
                    "waypoint times strictly increase"
                )
        return self
