"""One master tick (1 kHz): observer, fixture force, impedance torque, port metering.

Pure: measured joints and the newest fixture command in, joint torque and the port
report out. A stale command is faded out, never kept: past ``command_timeout_s`` its
stiffness falls to zero over ``stale_fade_s`` (SPEC: "stale fixture command → the master
fades the fixture out"; lowering the stiffness releases spring energy, so the fade is
passive), and it is ignored outright once older than ``command_timeout_s + stale_fade_s``
or when stamped in the future.

Once a stale episode has begun, a command may raise the stiffness again only if it was
stamped at or after the episode's first stale tick. The engine stamps a command with the
time of the master report it was computed from, and every report of the episode says
``command_fresh = False``, on which the engine starts again from zero stiffness: such a
command fades the fixture back in. A command computed before the engine could know (in
flight when the fade began) would step the stiffness back up on the hand and spend tank
energy the engine did not budget for (the fade's released energy may have been discarded
at a full tank), so it is rendered no stiffer than the last tick and the episode goes on.
So is a command stamped later than it arrived (it was stamped in the future, on no report
of this master), and any command that is not fresh: a stale command only ever fades.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, FilePath

from hal.models.description import ArmDescription
from services.compiled import kernel
from services.master.dynamics import ArmDynamics
from services.master.impedance import ImpedanceParams, impedance_torque_split
from services.master.observer import MomentumObserver
from services.vf_engine.io_types import FixtureCommand
from services.vf_engine.port import PortMeter, PortReport, PortSample
from services.vf_engine.render import SpringLimits, render_fixture_force

Vec = NDArray[np.float64]


MAX_METERED_DT_S = 0.005  # [s]: five 1 kHz periods; the dVRK's watchdog cuts at 30 ms


class MasterConfig(BaseModel):
    """Master service parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    arm_model: FilePath | None = Field(
        None,
        description="the MTM's description YAML (hal/models/mtm.yaml's schema) with its "
        "identified link inertias and joint friction (nothing else may differ); None: "
        "the built-in one, whose masses are plausible "
        "guesses (SPEC §7). On a real MTM the observer reads any model error as a hand "
        "force, and the free 1.5 kg mass renders it: give the identified model there",
    )
    mass_kg: float = Field(1.5, gt=0.05, le=20.0, description="rendered mass m [kg]")
    damping_n_s_per_m: float = Field(0.0, ge=0.0, le=100.0, description="rendered D [N s/m]")
    observer_gain_per_s: float = Field(300.0, gt=0.0, le=2000.0, description="K_I [1/s]")
    null_damping_per_s: float = Field(20.0, ge=0.0, le=500.0, description="wrist decay [1/s]")
    max_stiffness_n_per_m: float = Field(800.0, gt=0.0, le=3000.0)
    max_spring_force_n: float = Field(8.0, gt=0.0, le=30.0)
    max_damping_force_n: float = Field(4.0, gt=0.0, le=30.0)
    command_timeout_s: float = Field(0.03, gt=0.0, le=1.0, description="watchdog [s]")
    stale_fade_s: float = Field(0.2, gt=0.0, le=5.0, description="fade-out when stale [s]")
    require_arm_ready: bool = Field(
        True,
        description="command the MTM only while its operating_state says ENABLED, homed "
        "and not busy, once one is heard (before: as ready; False: ignore it)",
    )

    @property
    def limits(self) -> SpringLimits:
        """Saturations of the rendered fixture spring."""
        return SpringLimits(
            self.max_spring_force_n, self.max_damping_force_n, self.max_stiffness_n_per_m
        )


class MasterTick(NamedTuple):
    """What one tick produced.

    Attributes:
        tau: Joint torque (n,) to command, within the joints' limits (ftmax), [N m].
        x_m, xdot_m_per_s: Handle position and velocity (3,), MTM base frame.
        f_h_hat_n: Estimated hand force (3,) [N].
        f_vf_n: Fixture force rendered this tick (3,) [N]: scaled down when the joints'
            limits would not fit its torque (this is what the port meter accounts).
        report: Port report (running sums) after this tick.
        command_fresh: False if the command was stale (fading or ignored).
        stiffness_n_per_m: Stiffness actually rendered (after fade and saturation).
        damping_power_w: Power dissipated by the fixture damper this tick, [W].
        fixture_share: α ∈ [0, 1]: the share of the fixture the joints' limits let
            through this tick (1: all of it; 0 on a tick the arm took no commands).
    """

    tau: Vec
    x_m: Vec
    xdot_m_per_s: Vec
    f_h_hat_n: Vec
    f_vf_n: Vec
    report: PortReport
    command_fresh: bool
    stiffness_n_per_m: float
    damping_power_w: float
    fixture_share: float = 1.0


class MasterCore:
    """The master's control law around one MTM description."""

    def __init__(self, desc: ArmDescription, config: MasterConfig | None = None):
        self.config = config or MasterConfig()
        c = self.config
        self.dynamics = ArmDynamics(desc)
        self.observer = MomentumObserver(c.observer_gain_per_s, self.dynamics.n)
        self.impedance = ImpedanceParams(c.mass_kg, c.damping_n_s_per_m, c.null_damping_per_s)
        self._limits = c.limits  # built once: the property makes a new one at each access
        self.meter = PortMeter()
        self._tau = np.zeros(self.dynamics.n)
        self._t_prev: float | None = None
        self._ftmax = np.asarray(desc.ftmax, dtype=np.float64)  # joint torque limits [N m]
        self._neg_ftmax = -self._ftmax
        self._k_rendered = 0.0  # stiffness of the last tick [N/m]
        self._stale_since_s: float | None = None  # first stale tick of an episode [s]
        self._cut_at_s: float | None = None  # newest tick the joints cut the fixture [s]
        self._cap_share = 1.0  # this tick's stiffness under the cut's cap / the one asked
        self._command_stamp_s = math.nan  # stamp of the newest command seen [s] ...
        self._command_arrived_s = math.nan  # ... and the tick it first arrived [s]
        self._x_finite: Vec | None = None  # the last finite handle position metered [m]
        # The compiled parts of the law are compiled (or loaded from their cache) now,
        # not in the first 1 kHz tick.
        q0 = np.clip(np.zeros(self.dynamics.n), desc.qmin, desc.qmax)
        terms, zero = self.dynamics.terms(q0, np.zeros_like(q0)), np.zeros(3)
        MomentumObserver(c.observer_gain_per_s, self.dynamics.n).update(terms, q0, q0, 1e-3)
        f_h = MomentumObserver.cartesian_force(terms, q0)
        self._saturate(*impedance_torque_split(terms, q0, f_h, zero, self.impedance))
        render_fixture_force(zero, zero, zero, np.eye(3), 1.0, c.mass_kg, self._limits)

    def step(self, t_s: float, q: Vec, qd: Vec, command: FixtureCommand | None) -> MasterTick:
        """One tick at time ``t_s`` [s] from measured ``q``, ``qd`` (n,)."""
        if self._t_prev is None:
            # A (re)started master renders nothing computed before it ran: a command
            # already in flight then (from an engine that has not yet seen this master's
            # new port meter) would otherwise step the stiffness at full K.
            self._stale_since_s = t_s
        dt = 0.001 if self._t_prev is None else max(t_s - self._t_prev, 1e-6)
        self._t_prev = t_s
        terms = self.dynamics.terms(q, qd)
        r = self.observer.update(terms, qd, self._tau, dt)
        f_h = MomentumObserver.cartesian_force(terms, r)
        k, fresh = self._stiffness(t_s, command)
        if command is not None and k > 0.0:
            rendered = render_fixture_force(
                terms.x_m,
                terms.xdot_m_per_s,
                command.x_d_m,
                command.projector,
                k,
                self.config.mass_kg,
                self._limits,
            )
            f_vf, v, p = rendered.force_n, rendered.spring_energy_j, rendered.damping_power_w
        else:
            f_vf, v, p = np.zeros(3), 0.0, 0.0
        tau_free, tau_fixture = impedance_torque_split(terms, qd, f_h, f_vf, self.impedance)
        self._tau, share = self._saturate(tau_free, tau_fixture)
        x_m = terms.x_m
        if not math.isfinite(
            sum(self._tau.tolist()) + sum(f_h.tolist()) + sum(x_m.tolist()) + v + p
        ):
            # A state the model cannot evaluate (the node's decoders keep such samples
            # out; this guards the core on its own): gravity only this tick, no fixture
            # metered, and the observer restarts, else its residual stayed NaN for good.
            self.observer.reset()
            g = terms.g if math.isfinite(sum(terms.g.tolist())) else np.zeros_like(terms.g)
            self._tau = self.within_limits(g)
            f_h, f_vf, v, p, k, share = np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, 1.0
            if math.isfinite(sum(x_m.tolist())):
                self._x_finite = x_m
            elif self._x_finite is not None:
                x_m = self._x_finite  # a NaN position would leave the meter's work NaN
        else:
            self._x_finite = x_m
        if share < 1.0:
            # The joints' limits cut the fixture to α of itself: what renders is the
            # spring α k, so its force, damping and energy are metered at α. (Metering the
            # whole V made the tank pay for a spring that was not there: at 0.7 m/s, with
            # α = 0, it fell from 10 to 0.2 mJ, below ε.) The engine, told α, lowers its
            # stiffness to α k, so that α recovering is a stiffness increase it gates.
            f_vf, v, p, k = share * f_vf, share * v, share * p, share * k
            # Until a command computed from a report of this cut arrives, no tick renders
            # stiffer than this one: α back at 1 on the next tick, under the same command,
            # was a rise no tank gated (review finding: the spring's 20 mJ counted released
            # at the cut's report, then back on the hand, the tank at −10.3 mJ).
            self._cut_at_s = t_s
        # What a stale command may never exceed is the stiffness this tick rendered,
        # after the joints' cut and the non-finite fallback: capping against the one asked
        # for let a command that stopped coming step back up once a cut ended, a rise no
        # tank gated (review finding: 0 → 491 N/m stale, the tank at −5.6 mJ).
        self._k_rendered = k
        # The damper's dissipation (which the paper's tank law harvests) is metered over
        # at most MAX_METERED_DT_S: a stalled loop or a glitched stamp (100 s ahead)
        # would credit dissipation over a period in which the device's watchdog had cut
        # the torque. Metering less than was dissipated is always passive.
        report = self.meter.add(PortSample(x_m, f_vf, v, p, min(dt, MAX_METERED_DT_S)))
        # The share reported counts the cut's cap too (the stiffness rendered over the one
        # asked): told the joints' share alone, 1 while the cap held the stiffness down,
        # the engine kept asking 578 N/m where 512 rendered, a rise it never budgeted.
        share *= self._cap_share
        return MasterTick(
            self._tau, terms.x_m, terms.xdot_m_per_s, f_h, f_vf, report, fresh, k, p, share
        )

    def release(self, t_s: float, q: Vec, qd: Vec) -> MasterTick:
        """A tick at ``t_s`` [s] on which the MTM takes no commands (its operating state:
        homing, disabled, faulted): nothing rendered, and nothing of it carried over.

        The torque on the arm is its own controller's, unknown here, so the observer
        restarts (fed the law's torque, its residual would read that controller as a hand
        force); the port meters zero force; and the fixture comes back only as after a
        stale episode, through a command computed from a report of this one."""
        if self._t_prev is None or self._stale_since_s is None:
            # (A first tick, as after a clock restart: an episode kept from the old
            # clock could be ended by no command of the new one: review finding.)
            self._stale_since_s = t_s
        dt = 0.001 if self._t_prev is None else max(t_s - self._t_prev, 1e-6)
        self._t_prev = t_s
        self.observer.reset()
        self._tau = np.zeros(self.dynamics.n)
        self._k_rendered = 0.0
        terms = self.dynamics.terms(q, qd)
        x_m, zero = terms.x_m, np.zeros(3)
        if math.isfinite(sum(x_m.tolist())):
            self._x_finite = x_m
        elif self._x_finite is not None:
            x_m = self._x_finite
        report = self.meter.add(PortSample(x_m, zero, 0.0, 0.0, min(dt, MAX_METERED_DT_S)))
        return MasterTick(
            self._tau, terms.x_m, terms.xdot_m_per_s, zero, zero, report, False, 0.0, 0.0, 0.0
        )

    def restart_clock(self) -> None:
        """The measurement clock restarted: the next tick is a first tick again (the
        nominal period, and nothing rendered that was computed before it: a command
        stamped on the old clock would otherwise read as one from the future, or as fresh).

        The command in hand is forgotten too: kept, it could look fresh on the new clock
        and, having arrived within the new stale episode, end it (review finding: a faded
        command back at 600 N/m after a restart onto a time just before its stamp)."""
        self._t_prev = None
        self._command_stamp_s = self._command_arrived_s = math.nan
        self._cut_at_s = None  # (a first tick renders nothing before a new command anyway)

    def within_limits(self, tau: Vec) -> Vec:
        """``tau`` (n,) [N m] clipped to the joints' limits (±ftmax)."""
        return np.minimum(np.maximum(tau, self._neg_ftmax), self._ftmax)

    def gravity_torque(self, q: Vec) -> Vec:
        """Gravity compensation only at ``q`` (n,), within the joints' limits [N m]."""
        return self.within_limits(self.dynamics.terms(q, np.zeros_like(q)).g)

    def _saturate(self, tau_free: Vec, tau_fixture: Vec) -> tuple[Vec, float]:
        """(joint torque (n,) within ±ftmax [N m], share α ∈ [0, 1] of the fixture in it).

        The torque without the fixture is clipped to the joints' limits as the device
        would; the fixture then gets the largest share α its torque fits in. Clipping the
        sum instead would deliver a force other than f_vf at the handle while the port
        meter (and so the tank) accounted f_vf: here what is metered is α f_vf, the force
        the torque actually renders.
        """
        tau = np.empty_like(tau_free)
        share = _saturate(tau_free, tau_fixture, self._neg_ftmax, self._ftmax, tau)
        return tau, share

    def _stiffness(self, t_s: float, command: FixtureCommand | None) -> tuple[float, bool]:
        """(stiffness to render [N/m], whether the command is fresh) at ``t_s`` [s].

        A command that is not fresh never renders stiffer than the last tick (it only
        fades), and a stale episode ends only on a fresh command stamped within it and no
        later than it first arrived here: the engine stamps a command with the time of the
        master report it was computed from, so a command stamped after its arrival (a
        future-stamped one, trusted once the clock caught up with it) came from no report
        of this master, and one stamped before the episode was computed before the fade.
        """
        if command is not None and not math.isfinite(command.t_s + command.stiffness_n_per_m):
            # No command (the wire's decoders keep NaN out; this guards the core on its
            # own), before its stamp is stored: min/max pass a NaN through, a NaN kept as
            # the last rendered stiffness disabled the stale cap (min(k, nan) is k), and a
            # NaN kept as the newest stamp gave the next command a fresh arrival, which
            # then ended a stale episode at full stiffness (review findings).
            command = None
        k, fresh = self._watchdog(t_s, command)
        if command is not None and command.t_s != self._command_stamp_s:
            self._command_stamp_s, self._command_arrived_s = command.t_s, t_s
        since = self._stale_since_s
        if not fresh:
            k = min(k, self._k_rendered)
            if since is None:
                self._stale_since_s = t_s
        elif since is not None and command is not None:  # (fresh implies a command)
            if since <= command.t_s <= self._command_arrived_s:
                self._stale_since_s = None
            else:
                k, fresh = min(k, self._k_rendered), False
        cut, self._cap_share = self._cut_at_s, 1.0
        if cut is not None and command is not None:
            if cut <= command.t_s <= self._command_arrived_s:
                self._cut_at_s = None  # the engine has seen the cut, and gates any rise
            elif k > self._k_rendered:
                self._cap_share, k = self._k_rendered / k, self._k_rendered
        return k, fresh

    def _watchdog(self, t_s: float, command: FixtureCommand | None) -> tuple[float, bool]:
        """The command's stiffness [N/m] faded by its age, and whether it is fresh."""
        if command is None:
            return 0.0, False
        c = self.config
        age = t_s - command.t_s
        k = min(max(command.stiffness_n_per_m, 0.0), c.max_stiffness_n_per_m)
        if age < -c.command_timeout_s:
            return 0.0, False  # stamped in the future: another clock, never trusted
        if age <= c.command_timeout_s:
            return k, True
        u = (age - c.command_timeout_s) / c.stale_fade_s
        if u >= 1.0:
            return 0.0, False
        return k * 0.5 * (1.0 + math.cos(math.pi * u)), False


@kernel
def _saturate(tau_free, tau_fixture, lo, hi, tau):  # type: ignore[no-untyped-def]
    """:meth:`MasterCore._saturate`, compiled (numba): writes the torque into ``tau`` (n,),
    returns α. A non-finite value is never clipped into a finite torque (numpy's clip
    made ±inf ±ftmax): it propagates to ``tau``, where the core's finite check sees it."""
    n = tau.shape[0]
    within = True
    for j in range(n):
        t = tau_free[j] + tau_fixture[j]
        tau[j] = t
        within = within and lo[j] <= t <= hi[j]
    if within:
        return 1.0  # the common case: nothing saturates
    share = 1.0
    for j in range(n):
        free = min(max(tau_free[j], lo[j]), hi[j]) if math.isfinite(tau_free[j]) else tau_free[j]
        tau[j] = free
        if tau_fixture[j] > 0.0:
            share = min(share, (hi[j] - free) / tau_fixture[j])
        elif tau_fixture[j] < 0.0:
            share = min(share, (lo[j] - free) / tau_fixture[j])
    share = max(share, 0.0)
    for j in range(n):
        t = tau[j] + share * tau_fixture[j]
        tau[j] = min(max(t, lo[j]), hi[j]) if math.isfinite(t) else t
    return share
