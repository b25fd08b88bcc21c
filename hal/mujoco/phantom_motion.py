"""Scripted phantom motion: the scenario's sine and step translations (typed data) and
their sum over time.

Emulates organ motion (breathing: a slow sine) and environment changes (a shifted phantom:
a smoothed step). The phantom is a mocap body, so the motion is kinematic: it is imposed,
whatever the tool does. MuJoCo gives mocap bodies no velocity, so the surface damping and
the contact act on the motion relative to the phantom frame only (fine for slow motion).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from hal.mujoco.fields import Amplitude5cm, Angle, Frozen, Offset20cm, Real, Time

Vec = NDArray[np.float64]


class SineMotion(Frozen):
    """Phantom translation amplitude_m · sin(2π frequency_hz (t − start_s) + phase_rad) for
    start_s ≤ t < stop_s (world frame). amplitude_m each in [−5 cm, 5 cm]; frequency_hz in
    (0, 5]; start_s, stop_s ≥ 0 in [s] (stop_s None: forever)."""

    kind: Literal["sine"]
    amplitude_m: tuple[Amplitude5cm, Amplitude5cm, Amplitude5cm]
    frequency_hz: Real = Field(gt=0.0, le=5.0)
    phase_rad: Angle = 0.0
    start_s: Time = 0.0
    stop_s: Time | None = None

    @model_validator(mode="after")
    def _window(self) -> SineMotion:
        if self.stop_s is not None and not self.stop_s > self.start_s:
            raise ValueError(f"stop_s ({self.stop_s}) must be > start_s ({self.start_s})")
        return self


class StepMotion(Frozen):
    """Phantom translation by displacement_m (3,) in [m] (each in [−0.2, 0.2], world frame)
    starting at t_s [s], ramped smoothly over ramp_s in [0, 60] s (0: a true step)."""

    kind: Literal["step"]
    t_s: Time
    displacement_m: tuple[Offset20cm, Offset20cm, Offset20cm]
    ramp_s: Real = Field(0.5, ge=0.0, le=60.0)


PhantomMotion = Annotated[SineMotion | StepMotion, Field(discriminator="kind")]


def smoothstep(s: float) -> float:
    """Minimum-jerk blend 0 → 1 for s in [0, 1] (zero velocity and acceleration at the ends)."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class PhantomTrajectory:
    """Phantom-frame position in the world over time: rest position plus the motions."""

    def __init__(self, rest_position_m: Sequence[float], motions: Sequence[PhantomMotion]):
        self.rest_position_m = np.array(rest_position_m, dtype=float)  # (3,)
        # (amplitude (3,) [m], ω [rad/s], phase [rad], start [s], stop [s]) per sine
        self._sines = [
            (
                np.array(m.amplitude_m),
                2.0 * math.pi * m.frequency_hz,
                m.phase_rad,
                m.start_s,
                math.inf if m.stop_s is None else m.stop_s,
            )
            for m in motions
            if isinstance(m, SineMotion)
        ]
        self._steps = [
            (np.array(m.displacement_m), m.t_s, m.ramp_s)
            for m in motions
            if not isinstance(m, SineMotion)
        ]
        self._out = np.zeros(3)

    @property
    def is_static(self) -> bool:
        return not self._sines and not self._steps

    def position_at(self, t_s: float) -> Vec:
        """(3,) phantom position in [m], world frame, at t_s [s]; a view valid until the next
        call."""
        out = self._out
        out[:] = self.rest_position_m
        for amplitude, omega, phase, start, stop in self._sines:
            if start <= t_s < stop:
                out += amplitude * math.sin(omega * (t_s - start) + phase)
        for displacement, t0, ramp in self._steps:
            if t_s >= t0:
                w = 1.0 if ramp <= 0.0 else smoothstep((t_s - t0) / ramp)
                out += displacement * w
        return out
