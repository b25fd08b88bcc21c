"""The scripted surgeon: a hand impedance pulling the MTM handle along the planned motion.

    x_eq = x_plan(t) + x_tremor(t) + P_seg x_wander(t)
    f_h  = K_h (x_eq − x) + D_h (ẋ_eq − ẋ),   ‖f_h‖ ≤ max_force_n,   f_h = 0 when not grasping

x is the handle (MTM tool point) in the MTM base frame; ẋ its backward difference. The plan
is interpolated between waypoints (minimum jerk: the hand rests at each waypoint; or
linear). Tremor: a sinusoid per axis at a frequency in the tremor band; wander: a slow
sinusoid per axis, projected perpendicular to the current plan segment (lateral). The
frequencies and phases come from the scenario seed. Pedal and presence events of the plan
take effect at their waypoint's time; a "tap" reads TAP for `TAP_S`, then RELEASED.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray

from hal.interfaces import PedalState
from hal.mujoco.phantom_motion import smoothstep
from hal.mujoco.plan import SurgeonSetup

Vec = NDArray[np.float64]
TAP_S = 0.1  # [s] a quick tap reads TAP this long


def _smoothstep_rate(s: float) -> float:
    """d smoothstep / ds."""
    if s <= 0.0 or s >= 1.0:
        return 0.0
    return 30.0 * s * s * (1.0 - s) * (1.0 - s)


class ScriptedSurgeon:
    """Hand force and console events of a `SurgeonSetup`, evaluated once per tick."""

    def __init__(self, setup: SurgeonSetup, dt_s: float, rng: np.random.Generator) -> None:
        self.setup = setup
        self.dt_s = dt_s
        self.k = setup.stiffness_n_per_m
        self.d = setup.damping_n_s_per_m
        plan = setup.plan
        m = len(plan)
        self._times = [w.t_s for w in plan]
        self._points = np.array([w.position_m for w in plan], dtype=float)  # (m, 3)
        self._deltas = np.diff(self._points, axis=0)  # (m − 1, 3) segment vectors
        self._min_jerk = setup.interpolation == "min_jerk"
        tr, wa = setup.tremor, setup.wander
        # Oscillators, stacked (tremor x y z, wander x y z): phase ω t + φ.
        tremor_omega = 2 * math.pi * rng.uniform(tr.frequency_min_hz, tr.frequency_max_hz, 3)
        tremor_phase = rng.uniform(0.0, 2 * math.pi, 3)
        wander_omega = 2 * math.pi * wa.frequency_hz * rng.uniform(0.5, 1.5, 3)
        wander_phase = rng.uniform(0.0, 2 * math.pi, 3)
        self._omega = np.concatenate([tremor_omega, wander_omega])  # (6,) [rad/s]
        self._phase = np.concatenate([tremor_phase, wander_phase])  # (6,) [rad]
        # Per plan segment (index i: from waypoint i−1 to i; 0 and m: at rest), the maps
        # from sin / cos of the oscillators to the equilibrium offset and its velocity; the
        # wander part is projected perpendicular to the segment (lateral).
        self._offset_maps = np.zeros((m + 1, 3, 6))
        self._velocity_maps = np.zeros((m + 1, 3, 6))
        for i in range(m + 1):
            lateral = np.eye(3)
            if 0 < i < m:
                length = float(np.linalg.norm(self._deltas[i - 1]))
                if length > 1e-6:
                    u = self._deltas[i - 1] / length
                    lateral = np.eye(3) - np.outer(u, u)
            offset = np.hstack([tr.amplitude_m * np.eye(3), wa.amplitude_m * lateral])
            self._offset_maps[i] = offset
            self._velocity_maps[i] = offset * self._omega
        self._plan = plan
        self.target_m = np.zeros(3)  # (3,) planned target x_plan(t), MTM base frame
        self.target_velocity_m_per_s = np.zeros(3)
        self.equilibrium_m = np.zeros(3)  # (3,) x_eq, with tremor and wander
        self.force_n = np.zeros(3)  # (3,) true hand force, MTM base frame
        self._arg = np.zeros(6)
        self._sin = np.zeros(6)
        self._cos = np.zeros(6)
        self._offset = np.zeros(3)
        self._offset_v = np.zeros(3)
        self._vel = np.zeros(3)
        self._x_prev = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: pedals released, presence and grasp as at the start of the plan."""
        s = self.setup
        self.coag = PedalState.RELEASED
        self.clutch = PedalState.RELEASED
        self.operator_present = s.operator_present_at_start
        self.grasp = s.grasp_at_start
        self.wander_gain = 1.0
        self._tap_until = {"coag": math.inf, "clutch": math.inf}
        self._next_event = 0
        self._next_event_t = self._times[0]
        self._next_tap_end_t = math.inf
        self._has_prev = False
        self.force_n[:] = 0.0
        self.interpolate(0.0)

    def interpolate(self, t_s: float) -> int:
        """Set target_m and its velocity at t_s; returns the plan segment index."""
        i = bisect.bisect_right(self._times, t_s)  # waypoints at or before t_s
        p, v = self.target_m, self.target_velocity_m_per_s
        if i == 0 or i == len(self._times):
            p[:] = self._points[0 if i == 0 else -1]
            v[:] = 0.0
            return i
        t0 = self._times[i - 1]
        span = self._times[i] - t0
        s = (t_s - t0) / span
        if self._min_jerk:
            w, rate = smoothstep(s), _smoothstep_rate(s) / span
        else:
            w, rate = s, 1.0 / span
        delta = self._deltas[i - 1]
        np.multiply(delta, w, p)
        p += self._points[i - 1]
        np.multiply(delta, rate, v)
        return i

    def _apply_events(self, t_s: float) -> None:
        for name in ("coag", "clutch"):
            if t_s >= self._tap_until[name]:
                setattr(self, name, PedalState.RELEASED)
                self._tap_until[name] = math.inf
        plan = self._plan
        while self._next_event < len(plan) and plan[self._next_event].t_s <= t_s:
            w = plan[self._next_event]
            for name in ("coag", "clutch"):
                state = getattr(w, name)
                if state is not None:
                    setattr(self, name, state)
                    self._tap_until[name] = t_s + TAP_S if state is PedalState.TAP else math.inf
            if w.operator_present is not None:
                self.operator_present = w.operator_present
            if w.grasp is not None:
                self.grasp = w.grasp
            if w.wander_gain is not None:
                self.wander_gain = w.wander_gain
            self._next_event += 1
        self._next_event_t = (
            plan[self._next_event].t_s if self._next_event < len(plan) else math.inf
        )
        self._next_tap_end_t = min(self._tap_until.values())

    def update(self, t_s: float, handle_m: Vec) -> Vec:
        """The hand force (3,) [N] at t_s for the handle at handle_m (3,) [m], both MTM base
        frame; returns force_n (a view, valid until the next update)."""
        if t_s >= self._next_event_t or t_s >= self._next_tap_end_t:
            self._apply_events(t_s)
        seg = self.interpolate(t_s)
        vel, x_prev = self._vel, self._x_prev
        if self._has_prev:
            np.subtract(handle_m, x_prev, vel)
            vel /= self.dt_s
        else:
            vel[:] = 0.0
            self._has_prev = True
        x_prev[:] = handle_m
        f = self.force_n
        if not self.grasp:
            f[:] = 0.0
            return f
        arg, sn, cs = self._arg, self._sin, self._cos
        np.multiply(self._omega, t_s, arg)
        arg += self._phase
        np.sin(arg, sn)
        np.cos(arg, cs)
        if self.wander_gain != 1.0:
            sn[3:] *= self.wander_gain
            cs[3:] *= self.wander_gain
        offset, offset_v = self._offset, self._offset_v
        np.dot(self._offset_maps[seg], sn, offset)
        np.dot(self._velocity_maps[seg], cs, offset_v)
        eq = self.equilibrium_m
        np.add(self.target_m, offset, eq)
        # f = K (x_eq − x) + D (ẋ_eq − ẋ)
        np.subtract(eq, handle_m, f)
        f *= self.k
        offset_v += self.target_velocity_m_per_s
        offset_v -= vel
        offset_v *= self.d
        f += offset_v
        norm = math.sqrt(float(f.dot(f)))
        if norm > self.setup.max_force_n:
            f *= self.setup.max_force_n / norm
        return f
