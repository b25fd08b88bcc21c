"""The simulated trocar force sensor: what a real one would report of the true contact force.

    y_k = y_{k−1} + α (f_k − y_{k−1}),   α = 1 − exp(−2π f_c dt)   (first-order, f_c [Hz])
    reading_k = y_k + bias + σ n_k,       n_k ~ N(0, I₃) from the scenario's seeded stream

i.e. the sensing element has a bandwidth, and the electronics add an offset and white noise.
Frame: the PSM base frame, force of the tissue on the tool, [N]. Noise is drawn in blocks
(same stream as drawing it sample by sample) to keep the per-tick cost down.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hal.mujoco.scenario import SensorSetup

Vec = NDArray[np.float64]
_BLOCK = 4096  # noise samples drawn at a time


class TrocarSensorModel:
    """Bias, noise and bandwidth of the trocar sensor at sample period dt_s [s]."""

    def __init__(self, setup: SensorSetup, dt_s: float, rng: np.random.Generator) -> None:
        self.setup = setup
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * setup.bandwidth_hz * dt_s)
        self.sigma_n = setup.noise_sigma_n
        self.bias_n = np.array(setup.bias_n, dtype=float)  # (3,)
        self._rng = rng
        self._noise = np.empty((_BLOCK, 3))
        self._next = _BLOCK
        self.filtered_n = np.zeros(3)  # (3,) y_k: the true force through the bandwidth
        self.reading_n = self.bias_n.copy()  # (3,) last reported force
        self.t_s = 0.0  # time of the last reading [s]

    def reset(self, true_force_n: Vec | None = None, t_s: float = 0.0) -> None:
        """Start settled on true_force_n (3,) (default zero) at t_s; the noise stream goes on."""
        self.filtered_n[:] = 0.0 if true_force_n is None else true_force_n
        self.reading_n[:] = self.filtered_n + self.bias_n
        self.t_s = t_s

    def update(self, true_force_n: Vec, t_s: float) -> Vec:
        """Sample the true force (3,) [N] at t_s [s]; returns the reading (a view, valid
        until the next update)."""
        y = self.filtered_n
        y += self.alpha * (true_force_n - y)
        if self._next == _BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._next = 0
        out = self.reading_n
        np.multiply(self._noise[self._next], self.sigma_n, out=out)
        self._next += 1
        out += y
        out += self.bias_n
        self.t_s = t_s
        return out
