"""One master tick (1 kHz): observer, fixture force, impedance torque, port metering.

Pure: measured joints and the newest fixture command in, joint torque and the port
report out. Which stiffness the command may render (its age, stale episodes, the cap
after a joint-limit cut) is :mod:`services.master.command_gate`'s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, FilePath

from hal.models.description import ArmDescription
from services.compiled import kernel
from services.master.command_gate import CommandGate
from services.master.dynamics import ArmDynamics
from services.master.impedance import ImpedanceParams, impedance_torque_split
from services.master.observer import MomentumObserver
from services.vf_engine.io_types import FixtureCommand
from services.vf_engine.port import PortMeter, PortReport, PortSample
from services.vf_engine.render import SpringLimits, damping_gain, render_fixture_force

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
        cut_stiffness_n_per_m: The stiffness rendered, if the joints cut the fixture or
            the cut's cap held it down this tick; inf otherwise [N/m]. The engine keeps
            its own below it: an absolute value, where α times the engine's newest
            stiffness compounded (α² after two reports: review finding).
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
    cut_stiffness_n_per_m: float = math.inf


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
        self.gate = CommandGate(c.command_timeout_s, c.stale_fade_s, c.max_stiffness_n_per_m)
        # No command damps more than critically at the largest stiffness [N s/m].
        self._max_damping = damping_gain(c.max_stiffness_n_per_m, c.mass_kg)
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
            self.gate.begin_episode(t_s, first_tick=True)
        dt = 0.001 if self._t_prev is None else max(t_s - self._t_prev, 1e-6)
        self._t_prev = t_s
        terms = self.dynamics.terms(q, qd)
        r = self.observer.update(terms, qd, self._tau, dt)
        f_h = MomentumObserver.cartesian_force(terms, r)
        k, fresh = self.gate.stiffness(t_s, command)
        # The charging damper (a floor on the damping) only from a fresh command: a stale
        # one fades, and renders nothing computed from data that old.
        d_min = 0.0 if command is None or not fresh else command.damping_n_s_per_m
        d_min = min(d_min, self._max_damping)  # (NaN: 0 in the renderer)
        if command is not None and (k > 0.0 or d_min > 0.0):
            rendered = render_fixture_force(
                terms.x_m,
                terms.xdot_m_per_s,
                command.x_d_m,
                command.projector,
                k,
                self.config.mass_kg,
                self._limits,
                d_min,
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
        self.gate.rendered(t_s, k, cut=share < 1.0)  # (until then, no tick renders stiffer)
        # The damper's dissipation (which the paper's tank law harvests) is metered over
        # at most MAX_METERED_DT_S: a stalled loop or a glitched stamp (100 s ahead)
        # would credit dissipation over a period in which the device's watchdog had cut
        # the torque. Metering less than was dissipated is always passive.
        report = self.meter.add(PortSample(x_m, f_vf, v, p, min(dt, MAX_METERED_DT_S)))
        # The share reported counts the cut's cap too (the stiffness rendered over the one
        # asked), and the stiffness then rendered goes with it: told the joints' share
        # alone, 1 while the cap held the stiffness down, the engine kept asking 578 N/m
        # where 512 rendered, a rise it never budgeted.
        share *= self.gate.cap_share
        k_cut = k if share < 1.0 else math.inf
        return MasterTick(
            self._tau, terms.x_m, terms.xdot_m_per_s, f_h, f_vf, report, fresh, k, p, share, k_cut
        )

    def release(self, t_s: float, q: Vec, qd: Vec) -> MasterTick:
        """A tick at ``t_s`` [s] on which the MTM takes no commands (its operating state:
        homing, disabled, faulted): nothing rendered, and nothing of it carried over.

        The torque on the arm is its own controller's, unknown here, so the observer
        restarts (fed the law's torque, its residual would read that controller as a hand
        force); the port meters zero force; and the fixture comes back only as after a
        stale episode, through a command computed from a report of this one."""
        self.gate.begin_episode(t_s, first_tick=self._t_prev is None)
        dt = 0.001 if self._t_prev is None else max(t_s - self._t_prev, 1e-6)
        self._t_prev = t_s
        self.observer.reset()
        self._tau = np.zeros(self.dynamics.n)
        self.gate.rendered(t_s, 0.0, cut=False)
        terms = self.dynamics.terms(q, qd)
        x_m, zero = terms.x_m, np.zeros(3)
        if math.isfinite(sum(x_m.tolist())):
            self._x_finite = x_m
        elif self._x_finite is not None:
            x_m = self._x_finite
        report = self.meter.add(PortSample(x_m, zero, 0.0, 0.0, min(dt, MAX_METERED_DT_S)))
        return MasterTick(
            self._tau, terms.x_m, terms.xdot_m_per_s, zero, zero, report, False, 0.0, 0.0, 0.0, 0.0
        )

    def restart_clock(self) -> None:
        """The measurement clock restarted: the next tick is a first tick again (the
        nominal period, and nothing rendered that was computed before it: a command
        stamped on the old clock would otherwise read as one from the future, or as fresh).

        The command in hand is forgotten too: kept, it could look fresh on the new clock
        and, having arrived within the new stale episode, end it (review finding: a faded
        command back at 600 N/m after a restart onto a time just before its stamp)."""
        self._t_prev = None
        self.gate.restart_clock()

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
