"""A synthetic plant for the core alone: an ideal rendered master, a hand, a flat tissue.

Used by ``pvf demo``, the core's closed-loop tests and its benchmark, before (and
independently of) the MuJoCo simulator. The master is the rendered impedance of SPEC §2
itself, M ẍ = f_h + f_vf with M = m I and D = 0, integrated at 1 kHz; the hand is a
spring-damper pulling the handle to a planned target, with tremor and lateral wander;
the tissue is the half space z < 0 of the slave frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from services.slave.teleop_map import TeleopMap
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import EngineInputs, FixtureCommand, Mode
from services.vf_engine.passivity import PassivityLedger
from services.vf_engine.port import PortMeter, PortSample
from services.vf_engine.render import SpringLimits, render_fixture_force

Vec3 = NDArray[np.float64]


@dataclass(frozen=True)
class PlanPoint:
    """What the scripted hand wants at one instant.

    Attributes:
        target_m: Hand target (3,), master frame, in [m].
        mode: Engine mode requested.
        coag: Coag pedal held.
    """

    target_m: Vec3
    mode: Mode
    coag: bool


Plan = Callable[[float], PlanPoint]


@dataclass(frozen=True)
class HandModel:
    """Hand impedance and disturbances (human-arm literature: 100–500 N/m, 5–20 N s/m)."""

    stiffness_n_per_m: float = 200.0
    damping_n_s_per_m: float = 10.0
    tremor_n: float = 0.15
    tremor_hz: float = 10.0
    wander_m: float = 0.003
    wander_hz: float = 0.2
    wander_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)  # master frame, unit


@dataclass
class SyntheticLog:
    """Per-VF-tick traces of a synthetic run (lists of floats or (3,) arrays)."""

    t_s: list[float] = field(default_factory=list)
    x_m: list[Vec3] = field(default_factory=list)
    slave_tip_m: list[Vec3] = field(default_factory=list)
    k_n_per_m: list[float] = field(default_factory=list)
    tank_j: list[float] = field(default_factory=list)
    margin_j: list[float] = field(default_factory=list)
    f_vf_n: list[float] = field(default_factory=list)
    held: list[bool] = field(default_factory=list)


def run_synthetic(
    core: VFEngineCore,
    plan: Plan,
    duration_s: float,
    seed: int,
    teleop: TeleopMap | None = None,
    hand: HandModel | None = None,
    tissue_stiffness_n_per_m: float = 400.0,
    ticks_per_vf: int = 5,
    dt_s: float = 0.001,
) -> tuple[SyntheticLog, PassivityLedger]:
    """Run ``core`` at 1/``ticks_per_vf`` of a 1 kHz master loop for ``duration_s``."""
    rng = np.random.default_rng(seed)
    tm = teleop or TeleopMap()
    hand = hand or HandModel()
    mass = core.config.mass_kg
    limits = core.config.limits
    x = plan(0.0).target_m.copy()
    v = np.zeros(3)
    cmd = FixtureCommand(0.0, x.copy(), np.zeros((3, 3)), 0.0, 0.0)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=3)
    wander_dir = np.asarray(hand.wander_axis, dtype=np.float64)
    ledger = PassivityLedger()
    ledger.start(core.tank.energy_j)
    log = SyntheticLog()
    meter = PortMeter()
    n = round(duration_s / dt_s)
    for k in range(n):
        t = k * dt_s
        p = plan(t)
        wander = hand.wander_m * np.sin(2 * np.pi * hand.wander_hz * t + phase[0]) * wander_dir
        tremor = hand.tremor_n * np.sin(2 * np.pi * hand.tremor_hz * t + phase)
        f_h = (
            hand.stiffness_n_per_m * (p.target_m + wander - x) - hand.damping_n_s_per_m * v + tremor
        )
        rendered = render_fixture_force(
            x,
            v,
            cmd.x_d_m,
            cmd.projector,
            cmd.stiffness_n_per_m,
            mass,
            limits,
            cmd.damping_n_s_per_m,
        )
        sample = PortSample(
            x.copy(), rendered.force_n, rendered.spring_energy_j, rendered.damping_power_w, dt_s
        )
        ledger.add(sample)
        report = meter.add(sample)
        if k % ticks_per_vf == 0:
            tip = tm.to_slave(x)
            depth = max(0.0, -tip[2])
            f_tissue = np.array([0.0, 0.0, tissue_stiffness_n_per_m * depth])
            out = core.step(
                EngineInputs(
                    t_s=t,
                    mode=p.mode,
                    coag_pressed=p.coag,
                    master=report,
                    master_velocity_m_per_s=v.copy(),
                    slave_tip_m=tip,
                    contact=bool(f_tissue[2] > 0.5),
                    contact_force_n=f_tissue,
                    teleop=tm,
                )
            )
            cmd = out.command
            log.t_s.append(t)
            log.x_m.append(x.copy())
            log.slave_tip_m.append(tip)
            log.k_n_per_m.append(out.state.k_n_per_m)
            log.tank_j.append(out.state.tank_energy_j)
            log.margin_j.append(ledger.close(core.tank.energy_j))
            log.f_vf_n.append(float(np.linalg.norm(rendered.force_n)))
            log.held.append(out.state.stiffness_held)
        # Semi-implicit Euler of the rendered dynamics M ẍ = f_h + f_vf (D = 0).
        v = v + dt_s * (f_h + rendered.force_n) / mass
        x = x + dt_s * v
    return log, ledger


__all__ = ["HandModel", "PlanPoint", "SpringLimits", "SyntheticLog", "run_synthetic"]
