"""One VF engine tick: modes, pedal, adaptation, shaping, tank gating (SPEC §3).

Pure: the caller passes the time, the master reports and the sensor data in, and gets the
fixture command and telemetry out. No clock is read, no message is sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.config import EngineConfig
from services.vf_engine.curve import fit_curve
from services.vf_engine.errors import VFError
from services.vf_engine.fixture import Fixture, FixtureKind
from services.vf_engine.io_types import (
    EngineInputs,
    EngineOutput,
    EngineState,
    FixtureCommand,
    Mode,
    Phase,
)
from services.vf_engine.line import LineFixture, fit_line_pose
from services.vf_engine.nearest import NearestPoint
from services.vf_engine.recorder import InteractionRecorder
from services.vf_engine.render import damping_gain, spring_energy
from services.vf_engine.shaping import fade_in, fade_out, spatial_beta
from services.vf_engine.so3 import track_pose
from services.vf_engine.tank import EnergyTank, TankLaw
from services.vf_engine.vec3 import norm3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

NOMINAL_DT_S = 0.005  # VF loop period of the paper, used before two ticks are seen
MOTION_SCALES = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.0)  # pose steps tried when the tank is low


@dataclass(frozen=True)
class _Candidate:
    fixture: Fixture
    s: float
    x_d_m: Vec3  # (3,) master frame
    projector: Mat3  # (3, 3) master frame
    rho_m: float
    near: NearestPoint


class VFEngineCore:
    """The VF engine's state machine and numerics for one fixture at a time.

    Args:
        config: Engine parameters.
        initial_line: Predefined line for pose mode (slave frame); ``None`` waits for
            the first pose fit.
    """

    def __init__(self, config: EngineConfig | None = None, initial_line: LineFixture | None = None):
        self.config = config or EngineConfig()
        c = self.config
        self.tank = EnergyTank(params=c.tank, law=c.tank_law)
        self._initial_line = initial_line
        self._pose_points = InteractionRecorder(spacing_m=c.point_spacing_m)
        self._drawing = InteractionRecorder(spacing_m=c.point_spacing_m)
        self._mode = Mode.OFF
        self._phase = Phase.NO_FIXTURE
        self._fixture: Fixture | None = None
        self._pending: Fixture | None = None
        self._versions = 0
        self._k = 0.0
        self._k_d_prev = 0.0
        self._near_prev: NearestPoint | None = None  # warm start, with its certificate
        self._t_prev: float | None = None
        self._t_fade_in = -math.inf
        self._t_fade_out = math.inf
        self._coag_prev = False
        self._last_error = ""
        self._command: FixtureCommand | None = None
        self._pose_target: tuple[Vec3, Mat3] | None = None
        self._pose_fit_count = -1  # recorder count at the last pose fit
        self._dt = NOMINAL_DT_S

    # ------------------------------------------------------------------ public
    @property
    def fixture(self) -> Fixture | None:
        """The fixture currently rendered (slave frame), if any."""
        return self._fixture

    def drawing_points(self) -> NDArray[np.float64]:
        """Points (N, 3) recorded for the current or last geometry drawing, slave frame."""
        return self._drawing.points()

    def step(self, inp: EngineInputs) -> EngineOutput:
        """Advance one VF tick and return the command the master should render."""
        self.tank.account(inp.master)
        dt = NOMINAL_DT_S if self._t_prev is None else max(inp.t_s - self._t_prev, 1e-6)
        self._t_prev = inp.t_s
        self._dt = dt
        last = self.tank.last_report
        if not inp.inputs_fresh or last is None:
            return self._zero_output(inp, "inputs stale" if last is not None else "")
        x_m = last.x_m
        self._record(inp)
        self._update_phase(inp)
        cand = self._candidate(x_m, inp, motion_scale=1.0)
        beta_s = (
            0.0
            if cand is None
            else spatial_beta(cand.rho_m, self.config.full_radius_m, self.config.vanish_radius_m)
        )
        beta_t = self._beta_time(inp.t_s)
        k_d = beta_s * beta_t * self.config.k_max_n_per_m if cand is not None else 0.0
        k_cand = self._track_stiffness(k_d, dt)
        k_new, cand, scale = self._gate(x_m, inp, cand, k_cand)
        if cand is not None:
            self._near_prev = cand.near
            if cand.fixture is not self._fixture and self._fixture is not None:
                self._fixture = cand.fixture  # the tank accepted (part of) the pose step
        self._k = k_new if cand is not None else 0.0
        self._k_d_prev = k_d
        self._command = self._make_command(inp.t_s, cand, self._k, x_m)
        return EngineOutput(
            self._command, self._state(inp, cand, beta_s, beta_t, k_d, k_cand, scale)
        )

    # ------------------------------------------------------------- phases
    def _record(self, inp: EngineInputs) -> None:
        if not inp.contact:
            return
        self._pose_points.offer(inp.slave_tip_m, inp.contact_force_n)
        if self._phase is Phase.RECORDING:
            self._drawing.offer(inp.slave_tip_m, inp.contact_force_n)

    def _update_phase(self, inp: EngineInputs) -> None:
        t = inp.t_s
        if inp.mode is not self._mode:
            self._mode = inp.mode
            self._pending = self._initial_line_fixture() if inp.mode is Mode.POSE else None
            self._begin_switch(t)
        if self._mode is Mode.GEOMETRY:
            self._pedal(inp.coag_pressed, t)
        self._coag_prev = inp.coag_pressed
        if self._phase is Phase.SWITCHING and self._k <= 0.0 and self._beta_time(t) == 0.0:
            self._fixture, self._pending = self._pending, None
            self._near_prev = None
            self._phase = Phase.ACTIVE if self._fixture is not None else Phase.NO_FIXTURE
            self._t_fade_in, self._t_fade_out = t, math.inf
        if self._mode is Mode.POSE:
            self._adapt_pose_target()

    def _begin_switch(self, t: float) -> None:
        if self._fixture is None and self._k <= 0.0:
            self._t_fade_out = -math.inf  # nothing to fade: switch at once
        elif self._phase is not Phase.SWITCHING:
            self._t_fade_out = t
        self._phase = Phase.SWITCHING

    def _pedal(self, pressed: bool, t: float) -> None:
        if pressed and not self._coag_prev:
            self._drawing.clear()
            self._pending = None
            self._begin_switch(t)
            self._phase = Phase.RECORDING
        elif not pressed and self._coag_prev and self._phase is Phase.RECORDING:
            self._pending = self._fit_drawing()
            if self._pending is None and self._fixture is not None:
                self._phase, self._t_fade_in, self._t_fade_out = Phase.ACTIVE, t, math.inf
            else:
                self._phase = Phase.SWITCHING

    def _fit_drawing(self) -> Fixture | None:
        pts = self._drawing.points()
        c = self.config
        if len(pts) < c.min_curve_points:
            self._last_error = f"drawing has {len(pts)} points; a curve needs {c.min_curve_points}"
            return None
        try:
            curve = fit_curve(pts, m=c.curve_m, rho=c.curve_rho)
        except VFError as exc:
            self._last_error = f"curve fit failed: {exc}"
            return None
        self._last_error = ""
        self._versions += 1
        return Fixture(
            FixtureKind.CURVE, curve, self._drawing.mean_normal(), c.free_normal, self._versions
        )

    def _initial_line_fixture(self) -> Fixture | None:
        line = self._initial_line
        if line is None:
            return None
        self._versions += 1
        return Fixture(
            FixtureKind.LINE, line, line.R[:, 2], self.config.free_normal, self._versions
        )

    def _adapt_pose_target(self) -> None:
        """Refit the line on the newest n_p points; start a fixture from the first fit."""
        c = self.config
        if self._pose_points.total_recorded == self._pose_fit_count:
            return  # no new point since the last fit: the target stands
        self._pose_fit_count = self._pose_points.total_recorded
        n = min(len(self._pose_points), c.pose_points)
        if n < max(10, min(c.pose_points, 10)):
            self._pose_target = None
            return
        pts = self._pose_points.points(last=c.pose_points)
        prev = None if self._fixture is None else self._fixture.geometry.d1(0.0)
        try:
            origin, R = fit_line_pose(pts, self._pose_points.mean_normal(last=c.pose_points), prev)
        except VFError as exc:
            self._last_error = f"pose fit failed: {exc}"
            self._pose_target = None
            return
        self._pose_target = (origin, R)
        if self._fixture is None and self._phase is Phase.NO_FIXTURE:
            self._versions += 1
            line = LineFixture(origin, R, c.line_length_m)
            self._fixture = Fixture(FixtureKind.LINE, line, R[:, 2], c.free_normal, self._versions)
            self._phase, self._t_fade_in = Phase.ACTIVE, self._t_prev or 0.0

    def _beta_time(self, t: float) -> float:
        c = self.config
        if self._phase in (Phase.SWITCHING, Phase.RECORDING):
            return (
                fade_out(t, self._t_fade_out, c.fade_out_s)
                if math.isfinite(self._t_fade_out)
                else 0.0
            )
        if self._phase is Phase.ACTIVE and self._mode is not Mode.OFF:
            return fade_in(t, self._t_fade_in, c.fade_in_s)
        return 0.0

    # ----------------------------------------------------- geometry and gating
    def _candidate(self, x_m: Vec3, inp: EngineInputs, motion_scale: float) -> _Candidate | None:
        """Nearest point on the (possibly pose-stepped) fixture, rendered in master space."""
        fx = self._fixture
        if fx is None:
            return None
        if motion_scale > 0.0 and fx.kind is FixtureKind.LINE and self._pose_target is not None:
            fx = self._stepped_line(fx, motion_scale)
        tm = inp.teleop
        near = fx.geometry.nearest(tm.to_slave(x_m), self._near_prev)
        R = tm.rotation_slave_from_master
        P = R.T @ fx.constrained_projector(near.s) @ R  # (3, 3) master frame
        x_d = tm.to_master(near.point)
        rho = norm3(P @ (x_d - x_m))
        return _Candidate(fx, near.s, x_d, P, rho, near)

    def _stepped_line(self, fx: Fixture, motion_scale: float) -> Fixture:
        line = fx.geometry
        target = self._pose_target
        if target is None or not isinstance(line, LineFixture):
            return fx
        c = self.config
        origin, R = track_pose(
            line.origin_m,
            line.R,
            target[0],
            target[1],
            c.pose_gain_position_per_s,
            c.pose_gain_orientation_per_s,
            self._dt * motion_scale,
        )
        moved = LineFixture(origin, R, line.length_m)
        return Fixture(fx.kind, moved, R[:, 2], fx.free_normal, fx.version)

    def _track_stiffness(self, k_d: float, dt: float) -> float:
        """Discrete (27) with α = 1: k + Λ_k dt (k_d − k) + Δk_d, clipped to [0, K_max]."""
        c = self.config
        gain = min(1.0, c.stiffness_gain_per_s * dt)
        k = self._k + gain * (k_d - self._k) + (k_d - self._k_d_prev)
        return min(max(k, 0.0), c.k_max_n_per_m)

    def _gate(
        self, x_m: Vec3, inp: EngineInputs, cand: _Candidate | None, k_cand: float
    ) -> tuple[float, _Candidate | None, float]:
        """Choose the stiffness and pose step the tank can pay for; returns (k, candidate, λ)."""
        if cand is None:
            return 0.0, None, 0.0
        law = self.tank.law
        if law is TankLaw.NONE:
            return k_cand, cand, 1.0
        f_max = self.config.max_spring_force_n
        if law is TankLaw.PAPER:
            k_new = k_cand
            if k_cand > self._k and not self.tank.stiffness_increase_allowed():
                k_new = self._k
            self.tank.on_stiffness_change(0.5 * cand.rho_m**2, k_new - self._k)
            return k_new, cand, 1.0
        v_now = self._command_energy(x_m)
        speed = norm3(inp.master_velocity_m_per_s)
        k_keep = min(self._k, k_cand)
        scales = MOTION_SCALES if cand.fixture is not self._fixture else (1.0,)
        k_afford = 0.0
        for scale in scales:
            if scale != 1.0:
                stepped = self._candidate(x_m, inp, scale)
                if stepped is None:
                    break
                cand = stepped
            budget = self.tank.budget_j(self._reserve_j(cand, k_cand, speed))
            k_afford = _stiffness_for_energy(v_now + budget, cand.rho_m, f_max)
            if k_afford >= k_keep:
                return min(k_cand, k_afford), cand, scale
        return min(k_cand, k_afford), cand, 0.0

    def _reserve_j(self, cand: _Candidate, k_cand: float, speed_m_per_s: float) -> float:
        """Energy in [J] set aside for what the next ticks may drain before they are seen.

        Two terms: the zero-order-hold leak ½ k ‖Δx‖² of each master tick until the
        next command, and the change of spring force times the distance travelled while
        the command is in flight.
        """
        c = self.config
        horizon_s = self._dt + c.command_lag_s
        ticks = horizon_s / c.dt_master_s
        step = speed_m_per_s * c.dt_master_s
        f_now = 0.0 if self._command is None else self._command.stiffness_n_per_m * cand.rho_m
        df = abs(k_cand * cand.rho_m - f_now)
        return ticks * 0.5 * k_cand * step * step + df * speed_m_per_s * horizon_s + 1e-6

    def _command_energy(self, x_m: Vec3) -> float:
        """V now, as the master rendered it (after its own fades and saturation)."""
        report = self.tank.last_report
        if report is not None:
            return report.spring_energy_j
        cmd = self._command
        if cmd is None:
            return 0.0
        rho = norm3(cmd.projector @ (cmd.x_d_m - x_m))
        return spring_energy(cmd.stiffness_n_per_m, rho, self.config.max_spring_force_n)

    # ------------------------------------------------------------- outputs
    def _make_command(
        self, t: float, cand: _Candidate | None, k: float, x_m: Vec3
    ) -> FixtureCommand:
        if cand is None or k <= 0.0:
            P = np.zeros((3, 3)) if cand is None else cand.projector
            x_d = np.array(x_m, dtype=np.float64) if cand is None else cand.x_d_m
            return FixtureCommand(t, x_d, P, 0.0, 0.0)
        return FixtureCommand(
            t, cand.x_d_m, cand.projector, k, damping_gain(k, self.config.mass_kg)
        )

    def _zero_output(self, inp: EngineInputs, reason: str) -> EngineOutput:
        # Dropping the stiffness releases spring energy: always passive, never stale.
        self._k = 0.0
        self._k_d_prev = 0.0
        x = np.zeros(3) if self.tank.last_report is None else self.tank.last_report.x_m
        self._command = FixtureCommand(inp.t_s, x, np.zeros((3, 3)), 0.0, 0.0)
        self._last_error = reason
        return EngineOutput(self._command, self._state(inp, None, 0.0, 0.0, 0.0, 0.0, 0.0))

    def _state(
        self,
        inp: EngineInputs,
        cand: _Candidate | None,
        beta_s: float,
        beta_t: float,
        k_d: float,
        k_cand: float,
        scale: float,
    ) -> EngineState:
        return EngineState(
            t_s=inp.t_s,
            mode=self._mode,
            phase=self._phase,
            fixture_version=0 if self._fixture is None else self._fixture.version,
            s_nearest=math.nan if cand is None else cand.s,
            distance_m=math.nan if cand is None else cand.rho_m,
            beta_space=beta_s,
            beta_time=beta_t,
            k_desired_n_per_m=k_d,
            k_n_per_m=self._k,
            stiffness_held=self._k < k_cand - 1e-9,
            motion_scale=scale,
            tank_energy_j=self.tank.energy_j,
            tank_underflows=self.tank.stats.underflows,
            n_points=len(self._drawing) if self._mode is Mode.GEOMETRY else len(self._pose_points),
            last_error=self._last_error,
            fixture_origin_m=None
            if self._fixture is None
            else np.asarray(self._fixture.geometry.position(0.5), dtype=np.float64).reshape(3),
        )


def _stiffness_for_energy(energy_j: float, rho_m: float, max_force_n: float) -> float:
    """Largest k whose saturated spring stretched by ρ stores at most ``energy_j`` [J]."""
    if energy_j <= 0.0:
        return 0.0
    if rho_m <= 1e-12:
        return math.inf
    if energy_j <= 0.5 * max_force_n * rho_m:  # below saturation: V = ½ k ρ²
        return 2.0 * energy_j / (rho_m * rho_m)
    denom = max_force_n * rho_m - energy_j  # saturated: V = F ρ − F²/(2k)
    return math.inf if denom <= 0.0 else max_force_n**2 / (2.0 * denom)
