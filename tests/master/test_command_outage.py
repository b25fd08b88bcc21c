"""A one-way outage of fixture commands: the master fades, and the fixture comes back
without a stiffness step and without emptying the tank below ε.

Pure cores in closed loop, no Zenoh: the master core (pinocchio MTM, the handle held still
by the hand 4 mm off a pose-mode line) and the VF engine core, the engine's command
reaching the master one VF tick (5 ms) later. The fixture has faded in (to K_max) by
2.5 s; from 3.0 s to 3.15 s the commands are lost
while the master's reports still reach the engine (a cut in one direction): the master's
watchdog fades the fixture out, the released spring energy is discarded by a full tank.
Deterministic (no random input); tolerances are stated at each assertion.
"""

import numpy as np
import pytest

from hal.models.description import load_arm
from services.master.core import MasterCore
from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import EngineInputs, FixtureCommand, Mode
from services.vf_engine.line import LineFixture

DT = 0.001
Q = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
OUTAGE_S = (3.0, 3.15)


def _run(outage_s: tuple[float, float], duration_s: float = 4.5):
    master = MasterCore(load_arm("mtm"))
    qd = np.zeros(7)
    x = master.dynamics.terms(Q, qd).x_m
    teleop = TeleopMap(scale=0.2, master_anchor_m=x.copy(), slave_anchor_m=np.zeros(3))
    # The line runs along slave y, 0.8 mm (4 mm at the master) beside the tip.
    line = LineFixture(np.array([0.0008, 0.0, 0.0]), np.eye(3), 0.1)
    engine = VFEngineCore(EngineConfig(pose_engage_on_fit=False), initial_line=line)
    tip = teleop.to_slave(x)
    force = np.array([0.0, 0.0, 1.0])  # pressing: contact, so the stiffness rises
    delivered: FixtureCommand | None = None
    in_flight: FixtureCommand | None = None
    k, f_norm, tank, fresh = [], [], [], []
    for i in range(round(duration_s / DT)):
        t = i * DT
        tick = master.step(t, Q, qd, delivered)
        k.append(tick.stiffness_n_per_m)
        f_norm.append(float(np.linalg.norm(tick.f_vf_n)))
        fresh.append(tick.command_fresh)
        if i % 5 == 0:
            lost = outage_s[0] <= t < outage_s[1]
            if in_flight is not None and not lost:
                delivered = in_flight  # the previous VF tick's command lands now
            inp = EngineInputs(
                t,
                Mode.POSE,
                False,
                tick.report,
                tick.xdot_m_per_s,
                tip,
                True,
                force,
                teleop,
                master_rendering=tick.command_fresh,
            )
            in_flight = engine.step(inp).command
            tank.append(engine.tank.energy_j)
    return np.array(k), np.array(f_norm), np.array(tank), np.array(fresh), engine


@pytest.fixture(scope="module")
def outage():
    return _run(OUTAGE_S)


def test_the_master_fades_the_fixture_out_during_the_outage(outage):
    k, _, _, fresh, _ = outage
    before = k[int(2.99 / DT)]
    assert before > 500.0  # engaged at (nearly) K_max = 600 N/m before the cut
    assert not fresh[int(3.1 / DT)]
    # 30 ms watchdog + 200 ms fade: by 3.15 s the fixture is more than half gone.
    assert k[int(3.149 / DT)] < 0.5 * before


def test_the_fixture_comes_back_without_a_stiffness_step(outage):
    k, f, _, _, _ = outage
    after = slice(int(OUTAGE_S[1] / DT), len(k))
    # Back to K_max by the end: the fixture is restored, not dropped for good.
    assert k[-1] > 500.0
    # Per master tick the rendered stiffness rises by at most 20 N/m and the force by at
    # most 0.05 N (the engagement fade-in over 0.5 s gives ≈ 1–6 N/m per tick); without
    # the rule the first command after the cut stepped k by ~440 N/m in one tick.
    assert np.diff(k[after]).max() <= 20.0
    assert np.diff(f[after]).max() <= 0.05


def test_the_tank_stays_within_its_bounds_through_the_outage(outage):
    _, _, tank, _, engine = outage
    cfg = engine.config
    assert tank.min() >= cfg.tank_lower_j - 1e-12  # ε, to round-off
    assert tank.max() <= cfg.tank_upper_j + 1e-12  # T̄
    assert engine.tank.stats.underflows == 0


def _fading_master(ticks: int) -> tuple[MasterCore, FixtureCommand, list[float]]:
    """A master alone, the handle still 4 mm off a lateral spring of 600 N/m commanded at
    t = 0 and never again: its stiffness over ``ticks`` ticks (stale after 30 ms)."""
    master = MasterCore(load_arm("mtm"))
    qd = np.zeros(7)
    x = master.dynamics.terms(Q, qd).x_m
    P = np.diag([1.0, 0.0, 0.0])
    first = FixtureCommand(0.0, x + np.array([0.004, 0.0, 0.0]), P, 600.0, 0.0)
    ks = [master.step(i * DT, Q, qd, first).stiffness_n_per_m for i in range(ticks)]
    return master, first, ks


def test_a_command_computed_before_the_fade_began_does_not_raise_the_stiffness():
    # Master alone: a stale episode begins at 40 ms; a command stamped 20 ms (fresh by its
    # age when it lands at 45 ms, but computed before the engine could have seen the
    # fade) is rendered no stiffer than the last tick; one stamped 45 ms is trusted.
    master, first, ks = _fading_master(45)
    assert ks[30] == 600.0 and ks[44] < 600.0  # stale after 30 ms, fading
    qd, P = np.zeros(7), first.projector
    early = FixtureCommand(0.020, first.x_d_m, P, 600.0, 0.0)
    tick = master.step(0.045, Q, qd, early)
    assert tick.stiffness_n_per_m <= ks[44] and not tick.command_fresh
    late = FixtureCommand(0.045, first.x_d_m, P, 300.0, 0.0)
    tick = master.step(0.046, Q, qd, late)
    assert tick.stiffness_n_per_m == 300.0 and tick.command_fresh


def test_a_late_stale_command_from_before_the_episode_only_fades():
    # Review finding: a command stamped before the episode, arriving late and itself
    # stale, was less aged than the one fading, so its fade rendered stiffer (410 N/m
    # after 300). A command that is not fresh never renders stiffer than the last tick.
    master, first, ks = _fading_master(131)
    assert 0.0 < ks[130] < 600.0  # fading since 31 ms
    late = FixtureCommand(0.025, first.x_d_m, first.projector, 600.0, 0.0)
    tick = master.step(0.131, Q, np.zeros(7), late)
    assert tick.stiffness_n_per_m <= ks[130] and not tick.command_fresh


def test_a_future_stamped_command_never_renders_when_the_clock_catches_up():
    # Review finding: a command stamped 0.5 s ahead was refused, then trusted once the
    # clock came within the timeout of its stamp: 0 → 600 N/m in one tick. Stamped after
    # it arrived, it comes from no report of this master, so it never ends the episode.
    master = MasterCore(load_arm("mtm"))
    qd = np.zeros(7)
    x = master.dynamics.terms(Q, qd).x_m
    ahead = FixtureCommand(0.5, x + np.array([0.004, 0.0, 0.0]), np.eye(3), 600.0, 0.0)
    ks = [master.step(i * DT, Q, qd, ahead).stiffness_n_per_m for i in range(600)]
    assert max(ks) == 0.0
    # A command of this master's own time still brings the fixture back.
    own = FixtureCommand(0.600, ahead.x_d_m, np.eye(3), 300.0, 0.0)
    tick = master.step(0.601, Q, qd, own)
    assert tick.stiffness_n_per_m == 300.0 and tick.command_fresh


def test_a_glitched_period_credits_no_dissipation_beyond_five_ticks():
    # Diff review: one tick stamped 100 s ahead was metered as a 100 s period, crediting
    # the damper's power over it to the tank (which then refills from nothing).
    master = MasterCore(load_arm("mtm"))
    x = master.dynamics.terms(Q, np.zeros(7)).x_m
    qd = np.full(7, 0.2)  # moving: the damper dissipates
    cmd = FixtureCommand(0.0, x + np.array([0.004, 0.0, 0.0]), np.eye(3), 600.0, 60.0)
    for i in range(10):
        tick = master.step(i * DT, Q, qd, cmd)
    before, power_w = tick.report.dissipated_j, tick.damping_power_w  # held to the next tick
    assert power_w > 0.1
    tick = master.step(100.0, Q, qd, cmd)
    credited = tick.report.dissipated_j - before
    assert credited == pytest.approx(power_w * 0.005, rel=1e-12)  # not × 100 s
