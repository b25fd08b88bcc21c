"""One VF engine tick: modes, pedal, adaptation, shaping, tank gating (SPEC §3).

Pure: the caller passes the time, the master reports and the sensor data in, and gets the
fixture command and telemetry out. No clock is read, no message is sent.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from services.config_types import POSITION_LIMIT_M
from services.vf_engine import newton_projection, so3
from services.vf_engine.candidate import Candidate, render_candidate
from services.vf_engine.charging import ChargingDamper
from services.vf_engine.config import EngineConfig
from services.vf_engine.energy_budget import reserve_j, stiffness_for_energy
from services.vf_engine.engagement import Engagement
from services.vf_engine.errors import InvalidInputError
from services.vf_engine.fixture import Fixture, FixtureKind
from services.vf_engine.input_checks import finite_inputs, withheld_because
from services.vf_engine.io_types import (
    EngineInputs,
    EngineOutput,
    EngineState,
    FixtureCommand,
    Mode,
    Phase,
)
from services.vf_engine.lifecycle import FixtureLifecycle
from services.vf_engine.line import LineFixture
from services.vf_engine.nearest import NearestPoint
from services.vf_engine.pose_tracking import PoseTracking
from services.vf_engine.render import command_damping, spring_energy
from services.vf_engine.saturation_cap import SaturationCap
from services.vf_engine.shaping import spatial_beta
from services.vf_engine.tank import EnergyTank, TankLaw

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
F3 = tuple[float, float, float]

NOMINAL_DT_S = 0.005  # VF loop period of the paper, used before two ticks are seen
# While the fixture fades out (a switch, a drawing), its engagement factor may not rise.
FADING_OUT = (Phase.SWITCHING, Phase.RECORDING)
MOTION_SCALES = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.0)  # pose steps tried when the tank is low


class VFEngineCore:
    """The VF engine's state machine and numerics for one fixture at a time.

    Args:
        config: Engine parameters.
        initial_line: Predefined line for pose mode (slave frame); ``None`` waits for
            the first pose fit.
        restarted: This engine replaces one that ran (a supervisor restart). Its tank
            goes on from the predecessor's as the master kept it; if the master has none
            (it restarted too), the tank starts at ε, not full: energy a
            full tank would give the fixture was never taken in.
    """

    def __init__(
        self,
        config: EngineConfig | None = None,
        initial_line: LineFixture | None = None,
        *,
        restarted: bool = False,
    ):
        self.config = config or EngineConfig()
        self.restarted = restarted
        c = self.config
        self.tank = EnergyTank(params=c.tank, law=c.tank_law)
        self.life = FixtureLifecycle(c, initial_line)
        self._k = 0.0
        self._k_d_prev = 0.0
        self._engagement = Engagement(c.engage_fade_s)
        self._engaged_prev = 0.0  # the engagement factor of the last tick with a fixture
        self._near_prev: NearestPoint | None = None  # warm start, with its certificate
        self._t_prev: float | None = None
        self._command: FixtureCommand | None = None
        self._dt = NOMINAL_DT_S
        self._withheld = ""  # why the last command was withheld (zero), if it was
        self._origin_cache: tuple[Fixture, F3] | None = None
        self.pose = PoseTracking(c)
        self._outside_prev = False  # last tick: a fixture, and the tool beyond its reach
        self._cap = SaturationCap()  # while the master's joints cut the fixture
        self.charger = ChargingDamper(c.tank_charge_damping_n_s_per_m, c.tank_lower_j)
        # Now, not at the first query on a curve fitted while running, or the first
        # pose-mode tick.
        newton_projection.compile_kernels()
        so3.compile_kernels()

    # ------------------------------------------------------------------ public
    def restart_clock(self, offset_s: float) -> None:
        """The inputs' clock jumped by ``offset_s`` [s] (new − old: a simulator reset,
        a robot's clock set back): every time the engine keeps (fades, engagement, the
        saturation hold) moves with it, so each goes on from where it stood, where on
        the old clock a fade-in would not resume until the new clock caught up."""
        self._t_prev = None
        self.life.shift_clock(offset_s)
        self._engagement.t_engaged_s += offset_s
        self._cap.shift_clock(offset_s)

    @property
    def fixture(self) -> Fixture | None:
        """The fixture currently rendered (slave frame), if any."""
        return self.life.fixture

    def drawing_points(self) -> NDArray[np.float64]:
        """Points (N, 3) recorded for the current or last geometry drawing, slave frame."""
        return self.life.drawing.points()

    def step(self, inp: EngineInputs) -> EngineOutput:
        """Advance one VF tick and return the command the master should render."""
        if not math.isfinite(inp.t_s):
            raise InvalidInputError(f"t_s = {inp.t_s!r} is out of range; valid: a finite time [s]")
        if not finite_inputs(inp):
            # Checked before the tank sees the report: one NaN in its sums would leave the
            # tank NaN for good, and a NaN budget gates nothing.
            return self._zero_output(inp, "non-finite input")
        if self.tank.last_report is None:  # the first report comes now
            inherited = inp.predecessor_tank_j
            if inherited is not None:
                self.tank.inherit(inherited)  # a restart: not a full tank again
            elif self.restarted:
                self.tank.inherit_lost()
        report = self.tank.account(inp.master)
        dt = NOMINAL_DT_S if self._t_prev is None else max(inp.t_s - self._t_prev, 1e-6)
        self._t_prev = inp.t_s
        self._dt = dt
        last = self.tank.last_report
        withheld = withheld_because(report, inp)
        if last is None or withheld:
            return self._zero_output(inp, withheld)
        self._withheld = ""
        x_m: F3 = last.x_m.tolist()  # the 200 Hz path runs on floats (see candidate.py)
        life, c = self.life, self.config
        life.record(inp, outside=self._outside_prev)
        if life.update(inp, self._k):
            self._near_prev = None
            life.pose_lock.release()
        fx = life.fixture
        cand = None if fx is None else self._candidate(fx, x_m, inp, motion_scale=1.0)
        beta_s = (
            0.0 if cand is None else spatial_beta(cand.rho_m, c.full_radius_m, c.vanish_radius_m)
        )
        # With no fixture at all, no contact is "outside" it: pose mode without a
        # predefined line would otherwise drop its points at every touch, never fitting.
        self._outside_prev = cand is not None and beta_s == 0.0
        beta_t = life.beta_time(inp.t_s)
        if cand is not None and fx is not None:
            may_render, engagement = self._may_render(fx, cand, inp), self._engagement
            if life.phase in FADING_OUT:
                factor = engagement.held(inp.t_s, may_render, self._engaged_prev)
            else:
                factor = engagement.beta(inp.t_s, may_render)
            self._engaged_prev = factor
            beta_t *= factor
        k_d = beta_s * beta_t * c.k_max_n_per_m if cand is not None else 0.0
        k_cand = self._track_stiffness(k_d, dt)
        if life.phase in FADING_OUT:
            # A fading fixture only weakens: (27) lagging a rising k_d kept rising towards
            # the falling one until they met (18 → 43 N/m in mode off: review finding).
            k_cand = min(k_cand, self._k)
        if self.tank.law is TankLaw.PORT:  # ours; the baselines are the laws as published
            k_cand = self._cap.limit(inp.t_s, inp.master_cut_stiffness_n_per_m, k_cand)
        k_new, cand, scale = self._gate(fx, x_m, inp, cand, k_cand, last.spring_energy_j)
        if cand is not None:
            self._near_prev = cand.near
            if cand.fixture is not fx and fx is not None:
                life.fixture = cand.fixture  # the tank accepted (part of) the pose step
        self._k = k_new if cand is not None else 0.0
        self._k_d_prev = k_d
        # Ours only: the baselines are the laws as published.
        held = self.tank.law is TankLaw.PORT and cand is not None and self._k < k_cand - 1e-9
        floor = self.charger.floor(held, self.tank.energy_j, self._k)
        command = self._make_command(inp.t_s, cand, self._k, x_m, floor)
        if command is None:
            return self._zero_output(inp, "non-finite or far-off fixture command withheld")
        self._command = command
        state = self._state(inp, life.fixture, cand, beta_s, beta_t, k_d, k_cand, scale)
        return EngineOutput(command, state)

    # ----------------------------------------------------- geometry and gating
    def _candidate(self, fx: Fixture, x_m: F3, inp: EngineInputs, motion_scale: float) -> Candidate:
        """Nearest point on the rendered fixture ``fx``, pose-stepped by ``motion_scale``
        of a tracking step if it is a line with a pose target, in master space."""
        target = self.life.pose_target
        if motion_scale > 0.0 and fx.kind is FixtureKind.LINE and target is not None:
            fx = self.pose.stepped(fx, target, self._dt * motion_scale)
        return render_candidate(fx, x_m, inp.teleop, self._near_prev)

    def _may_render(self, fx: Fixture, cand: Candidate, inp: EngineInputs) -> bool:
        """Whether ``fx`` may render now. A pose line only while it is locked on its fit,
        and, once pose mode is left (the line fading out), only if it was locked then: a
        line kept off because it was not on the surgeon's work stays off."""
        if not (self.config.pose_engage_on_fit and fx.kind is FixtureKind.LINE):
            return True
        if self.life.mode is Mode.POSE:
            return self._pose_engaged(cand, inp)
        return self.life.pose_lock.locked

    def _pose_engaged(self, cand: Candidate, inp: EngineInputs) -> bool:
        life = self.life
        return self.pose.engaged(
            life.pose_lock,
            life.pose_target,
            cand.fixture,
            inp.slave_tip_m,
            life.pose_span_m,
            life.pose_retrace_m,
        )

    def _track_stiffness(self, k_d: float, dt: float) -> float:
        """(27) with α = 1 by forward Euler: k + Λ_k dt (k_d,prev − k) + Δk_d, clipped to
        [0, K_max]. So the error k − k_d decays by (1 − Λ_k dt) per tick, as (27)'s does;
        with the new k_d in the proportional term it also grew by Λ_k dt Δk_d, and a
        rising k_d was overshot by up to Λ_k dt (10 % at 200 Hz: math review finding)."""
        c = self.config
        gain = min(1.0, c.stiffness_gain_per_s * dt)
        k = self._k + gain * (self._k_d_prev - self._k) + (k_d - self._k_d_prev)
        return min(max(k, 0.0), c.k_max_n_per_m)

    def _gate(
        self,
        fx: Fixture | None,
        x_m: F3,
        inp: EngineInputs,
        cand: Candidate | None,
        k_cand: float,
        v_now: float,
    ) -> tuple[float, Candidate | None, float]:
        """Choose the stiffness and pose step the tank can pay for; returns (k, candidate, λ).

        ``fx`` is the fixture rendered now, ``v_now`` the spring energy V in [J] the master
        reported with it (after its own fades and saturation).
        """
        if fx is None or cand is None:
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
        v0, v1, v2 = inp.master_velocity_m_per_s.tolist()
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        k_keep = min(self._k, k_cand)
        # A pose step that cannot be paid for is retried shorter; the common case (it can,
        # or the fixture does not move) evaluates the candidate once, in step().
        scales = MOTION_SCALES if cand.fixture is not fx else (1.0,)
        k_afford = 0.0
        for scale in scales:
            if scale != 1.0:
                cand = self._candidate(fx, x_m, inp, scale)
            f_now = 0.0 if self._command is None else self._command.stiffness_n_per_m * cand.rho_m
            reserve = reserve_j(self.config, self._dt, speed, k_cand, cand.rho_m, f_now)
            budget = self.tank.budget_j(reserve)
            k_afford = stiffness_for_energy(v_now + budget, cand.rho_m, f_max)
            if k_afford >= k_keep:
                return min(k_cand, k_afford), cand, scale
        return min(k_cand, k_afford), cand, 0.0

    # ------------------------------------------------------------- outputs
    def _make_command(
        self, t: float, cand: Candidate | None, k: float, x_m: F3, floor: float
    ) -> FixtureCommand | None:
        """The command to render, or ``None`` if any of its numbers is not finite or its
        point is beyond ±POSITION_LIMIT_M (a scale or anchor far off would put it there;
        the wire refuses such a command, and building it had stopped the engine).
        ``floor``: the charging damper's damping [N s/m] (charging.py), or 0."""
        if cand is None:
            k = d = 0.0
            x_d, P = x_m, _ZERO_P
        else:
            k = max(k, 0.0)
            x_d, P = cand.x_d_m, cand.projector
            d = command_damping(k, self.config.mass_kg, floor)
        # One sum: NaN and inf propagate through it (inf − inf is NaN).
        if not math.isfinite(k + sum(x_d) + sum(P)) or max(map(abs, x_d)) > POSITION_LIMIT_M:
            return None
        return FixtureCommand(t, np.array(x_d), np.array(P).reshape(3, 3), k, d)

    def _zero_output(self, inp: EngineInputs, reason: str) -> EngineOutput:
        # Dropping the stiffness releases spring energy: always passive, never stale.
        self._k = 0.0
        self._k_d_prev = 0.0
        self._engagement.interrupt()
        x = np.zeros(3) if self.tank.last_report is None else self.tank.last_report.x_m
        self._command = FixtureCommand(inp.t_s, x, np.zeros((3, 3)), 0.0, 0.0)
        self._withheld = reason
        state = self._state(inp, self.life.fixture, None, 0.0, 0.0, 0.0, 0.0, 0.0)
        return EngineOutput(self._command, state)

    def _fixture_origin(self, fx: Fixture | None) -> F3 | None:
        """Γ(½) of the rendered fixture ``fx``, cached per fixture object (telemetry only)."""
        if fx is None:
            return None
        if self._origin_cache is None or self._origin_cache[0] is not fx:
            self._origin_cache = (fx, _origin_of(fx))
        return self._origin_cache[1]

    def _state(
        self,
        inp: EngineInputs,
        fx: Fixture | None,
        cand: Candidate | None,
        beta_s: float,
        beta_t: float,
        k_d: float,
        k_cand: float,
        scale: float,
    ) -> EngineState:
        life = self.life
        mode = life.mode
        return EngineState.from_fields(
            {
                "t_s": inp.t_s,
                "mode": mode,
                "phase": life.phase,
                "fixture_version": 0 if fx is None else fx.version,
                "s_nearest": math.nan if cand is None else cand.s,
                "distance_m": math.nan if cand is None else cand.rho_m,
                "beta_space": beta_s,
                "beta_time": beta_t,
                "k_desired_n_per_m": k_d,
                "k_n_per_m": self._k,
                "stiffness_held": self._k < k_cand - 1e-9,
                "motion_scale": scale,
                "tank_energy_j": self.tank.energy_j,
                "tank_underflows": self.tank.stats.underflows,
                "n_points": len(life.drawing if mode is Mode.GEOMETRY else life.pose_points),
                "last_error": self._withheld or life.last_error,
                "fixture_origin_m": self._fixture_origin(fx),
                "tank_committed_j": self._committed_j(cand),
            }
        )

    def _committed_j(self, cand: Candidate | None) -> float:
        """The tank less what the command just made will cost it: the rise of the spring
        energy from what the master last reported to the commanded spring at the
        candidate's stretch [J]. A successor engine inheriting the tank itself would
        inherit the energy of that rise as well, and render it a second time."""
        last = self.tank.last_report
        if cand is None or self._k <= 0.0 or last is None or self.tank.law is not TankLaw.PORT:
            return self.tank.energy_j  # (the paper's law pays for its changes at once)
        v_new = spring_energy(self._k, cand.rho_m, self.config.max_spring_force_n)
        return self.tank.energy_j - max(0.0, v_new - last.spring_energy_j)


_ZERO_P = (0.0,) * 9  # no constrained axis


def _origin_of(fixture: Fixture) -> F3:
    g = fixture.geometry
    if isinstance(g, LineFixture):
        # Γ(½) is the centre; a pose-tracked line is a new fixture every tick, so skip the
        # evaluation (it only differs in the sign of a zero: O + 0·s).
        return g.origin_xyz
    x, y, z = np.asarray(g.position(0.5), dtype=np.float64).reshape(3).tolist()
    return (x, y, z)
