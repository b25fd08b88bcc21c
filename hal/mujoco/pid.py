"""The joint PID inside a simulated arm that tracks servo_jp, as the dVRK's mtsPID does.

    τ = kp e + clamp(ki ∫e dt, ±i_limit) + kd (q̇_ref − q̇),   e = q_ref − q,
    τ clamped to ±ftmax.

q̇_ref is the finite difference of the last two servo_jp commands over the time between
them when they come as a stream (at most `STREAM_INTERVAL_S` apart), so a stream at any
rate feeds its velocity forward; a lone command (a step) has q̇_ref = 0, so it does not kick
the derivative. q̇_ref drops to zero when no new command came for 1.5 command intervals.
The integrator does not wind up while the effort saturates.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hal.mujoco.scenario import PidGains

Vec = NDArray[np.float64]
STREAM_INTERVAL_S = 0.02  # [s] servo_jp commands closer than this form a stream (≥ 50 Hz)


class JointPid:
    """Discrete PID of n joints at period dt_s [s]; efforts in [N m | N]."""

    def __init__(self, gains: PidGains, ftmax: Vec, dt_s: float) -> None:
        self.kp = np.array(gains.kp, dtype=float)
        self.ki = np.array(gains.ki, dtype=float)
        self.kd = np.array(gains.kd, dtype=float)
        self.i_limit = np.array(gains.i_limit, dtype=float)
        self.ftmax = np.asarray(ftmax, dtype=float)
        self.dt_s = dt_s
        n = self.kp.size
        self.reference = np.zeros(n)  # (n,) q_ref [rad | m]
        self.reference_velocity = np.zeros(n)  # (n,) q̇_ref
        self._integral = np.zeros(n)  # ki ∫ e dt, [N m | N]
        self._t_ref_s = -np.inf
        self._ref_interval_s = dt_s
        # Per-tick work uses preallocated buffers and positional `out` (the cheapest numpy
        # calls): this runs at 1 kHz for every position-controlled arm.
        self._ki_dt = self.ki * dt_s
        self._neg_i_limit = -self.i_limit
        self._neg_ftmax = -self.ftmax
        self._effort = np.zeros(n)
        self._e = np.zeros(n)
        self._v = np.zeros(n)
        self._trial = np.zeros(n)
        self._free = np.zeros(n, dtype=bool)

    def reset(self, q: Vec, t_s: float) -> None:
        """Hold the present position q (n,): reference = q, no velocity, no integral."""
        self.reference[:] = q
        self.reference_velocity[:] = 0.0
        self._integral[:] = 0.0
        self._t_ref_s = t_s
        self._ref_interval_s = self.dt_s

    def hold(self) -> None:
        """Keep the present reference at rest: no velocity feed-forward now, and the next
        reference starts a new stream (its velocity is not taken from the step to it)."""
        self.reference_velocity[:] = 0.0
        self._t_ref_s = -math.inf

    def set_reference(self, q_ref: Vec, t_s: float) -> None:
        """A new servo_jp position q_ref (n,) received at t_s [s]."""
        interval = t_s - self._t_ref_s
        if 0.0 < interval <= STREAM_INTERVAL_S:
            np.subtract(q_ref, self.reference, self.reference_velocity)
            self.reference_velocity /= interval
            self._ref_interval_s = interval
        else:
            self.reference_velocity[:] = 0.0
        self.reference[:] = q_ref
        self._t_ref_s = t_s

    def effort(self, q: Vec, qd: Vec, t_s: float) -> Vec:
        """Effort (n,) at time t_s for measured q, q̇ (n,); a view, valid until the next call."""
        if t_s - self._t_ref_s > 1.5 * self._ref_interval_s:
            self.reference_velocity[:] = 0.0
        e, v, tau, trial, integral = self._e, self._v, self._effort, self._trial, self._integral
        np.subtract(self.reference, q, e)
        np.multiply(self.kp, e, tau)
        np.subtract(self.reference_velocity, qd, v)
        v *= self.kd
        tau += v
        # Integrate only where the effort leaves room (conditional anti-windup).
        np.multiply(self._ki_dt, e, trial)
        trial += integral
        np.minimum(trial, self.i_limit, out=trial)
        np.maximum(trial, self._neg_i_limit, out=trial)
        np.add(tau, trial, v)
        np.abs(v, v)
        np.less(v, self.ftmax, self._free)
        np.copyto(integral, trial, where=self._free)
        tau += integral
        np.minimum(tau, self.ftmax, out=tau)
        np.maximum(tau, self._neg_ftmax, out=tau)
        return tau
