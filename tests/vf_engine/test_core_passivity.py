"""The VF engine core in closed loop: tank bounds and the passivity inequality (SPEC §3.5).

The master trajectories here are prescribed (random, smooth) rather than reactive, which
is the adversarial case: the operator does not yield to the fixture, so every joule the
controller injects has to come out of the tank.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import EngineInputs, FixtureCommand, Mode, Phase
from services.vf_engine.line import LineFixture
from services.vf_engine.passivity import PassivityLedger
from services.vf_engine.port import PortMeter, PortSample
from services.vf_engine.render import render_fixture_force
from services.vf_engine.tank import TankLaw

DT = 0.001
MARGIN_TOL_J = 1e-12  # round-off of summing ~1e4 products of size ~1e-4 J
# Adversarial: the predefined line is rendered stiff at once (no waiting for a pose fit).
STIFF_AT_ONCE = EngineConfig(pose_engage_on_fit=False)


def smooth_random_trajectory(rng, duration_s, amp_m, max_hz):
    """x(t), v(t) as sums of 6 random sinusoids per axis below ``max_hz``."""
    f = rng.uniform(0.05, max_hz, size=(6, 3))
    a = rng.uniform(0, amp_m, size=(6, 3)) / 3
    ph = rng.uniform(0, 2 * np.pi, size=(6, 3))
    t = np.arange(int(duration_s / DT))[:, None, None] * DT
    arg = 2 * np.pi * f * t + ph
    return (a * np.sin(arg)).sum(axis=1), (a * 2 * np.pi * f * np.cos(arg)).sum(axis=1)


def drive(core, x, v, teleop, mode_at, coag_at, tissue_k=400.0, tips=None):
    """Run the prescribed trajectory; return the ledger and the states.

    ``tips`` (N, 3) overrides the slave tip (default: the teleoperated image of x).
    """
    ledger = PassivityLedger()
    ledger.start(core.tank.energy_j)
    cmd = FixtureCommand(0.0, x[0], np.zeros((3, 3)), 0.0, 0.0)
    meter, states = PortMeter(), []
    for k in range(len(x)):
        t = k * DT
        r = render_fixture_force(
            x[k], v[k], cmd.x_d_m, cmd.projector, cmd.stiffness_n_per_m, 1.5,
            core.config.limits, cmd.damping_n_s_per_m,
        )  # fmt: skip
        s = PortSample(x[k], r.force_n, r.spring_energy_j, r.damping_power_w, DT)
        ledger.add(s)
        report = meter.add(s)
        if k % 5 == 0:
            tip = teleop.to_slave(x[k]) if tips is None else tips[k]
            f = np.array([0.0, 0.0, tissue_k * max(0.0, -tip[2])])
            out = core.step(
                EngineInputs(t, mode_at(t), coag_at(t), report, v[k], tip, f[2] > 0.5, f, teleop)
            )
            cmd = out.command
            ledger.close(core.tank.energy_j)
            states.append(out.state)
    return ledger, states


def _beside_the_line(n, along_m=0.02):
    """Master x, v (n, 3) of a hand in contact 2 ± 2 mm (at 0.7 Hz) beside the line at
    master x = 5 mm, moving ± ``along_m`` along it at 0.2 Hz."""
    t = np.arange(n) * DT
    x = np.column_stack(
        [0.007 + 0.002 * np.sin(2 * np.pi * 0.7 * t), along_m * np.sin(2 * np.pi * 0.2 * t),
         np.full(n, -0.004)]
    )  # fmt: skip
    return x, np.gradient(x, DT, axis=0)


def pose_scenario(seed, law=TankLaw.PORT):
    rng = np.random.default_rng(seed)
    x, v = smooth_random_trajectory(rng, 12.0, amp_m=0.03, max_hz=1.5)
    x[:, 2] -= 0.004  # master 4 mm below the anchor → slave tip 0.8 mm in the tissue
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(STIFF_AT_ONCE.model_copy(update={"tank_law": law}), initial_line=line)
    return (*drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False), core)


@given(seed=st.integers(0, 2**31 - 1))
@settings(
    max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
def test_port_tank_keeps_bounds_and_passivity_in_pose_mode(seed):
    ledger, states, core = pose_scenario(seed)
    energies = [s.tank_energy_j for s in states]
    assert min(energies) >= core.config.tank_lower_j - 1e-12
    assert max(energies) <= core.config.tank_upper_j + 1e-15
    assert core.tank.stats.underflows == 0
    assert ledger.margin_min_j >= -MARGIN_TOL_J
    assert max(s.k_n_per_m for s in states) > 0.0  # the fixture was really on


def test_pose_mode_moves_the_fixture_and_the_tank_pays():
    _, states, core = pose_scenario(11)
    assert core.fixture is not None
    assert not np.allclose(core.fixture.geometry.origin_m, [0.001, 0.0, 0.0], atol=1e-4)
    assert min(s.tank_energy_j for s in states) < core.config.tank_upper_j - 1e-4


def test_no_tank_baseline_violates_passivity():
    # Constructed: the operator holds still 8 mm (master) off the line while the fixture
    # fades in; the spring energy ½ k ρ² appears from nowhere.
    n = 4000
    # The line sits at slave x = 1 mm, i.e. master x = 5 mm at scale 0.2; hold at 13 mm.
    x = np.tile([0.013, 0.0, -0.004], (n, 1))
    v = np.zeros_like(x)
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    results = {}
    for law in (TankLaw.NONE, TankLaw.PORT):
        core = VFEngineCore(STIFF_AT_ONCE.model_copy(update={"tank_law": law}), initial_line=line)
        ledger, states = drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False)
        tank_min = min(st.tank_energy_j for st in states)
        results[law] = (ledger.margin_min_j, max(s.k_n_per_m for s in states), tank_min)
        underflows = core.tank.stats.underflows
    margin_none, k_none, _ = results[TankLaw.NONE]
    margin_port, k_port, tank_min_port = results[TankLaw.PORT]
    assert k_none > 100.0 and margin_none < -1e-3  # ≈ −½·k·(8 mm)² of created energy
    # For the port law the margin is the energy discarded at T̄ whatever its gate does
    # (review finding: the gate switched off still gave −5e-18): what shows the gate
    # working is the tank held at ε or above, with no underflow.
    assert margin_port >= -MARGIN_TOL_J
    assert tank_min_port >= core.config.tank_lower_j - 1e-12 and underflows == 0
    assert k_port < k_none  # ours held the stiffness when the tank ran low


def test_paper_law_misses_the_energy_of_a_moving_fixture():
    # Constructed: the master holds still 9 mm (master) off the origin while the slave tip
    # reports interaction points along x_s = 0. The line starts at x_s = +1 mm (master 5 mm)
    # and is refitted onto the points, i.e. it moves away from the still operator: the
    # spring energy grows with no stiffness increase, which the paper's law does not see.
    n = 6000
    x = np.tile([0.009, 0.0, 0.0], (n, 1))
    v = np.zeros_like(x)
    t = np.arange(n) * DT
    tips = np.column_stack([0 * t, 0.01 * np.sin(2 * np.pi * 0.5 * t), np.full(n, -0.002)])
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    margins, offsets = {}, {}
    for law in (TankLaw.PAPER, TankLaw.PORT):
        core = VFEngineCore(STIFF_AT_ONCE.model_copy(update={"tank_law": law}), initial_line=line)
        ledger, _ = drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False, tips=tips)
        margins[law] = ledger.margin_min_j
        offsets[law] = core.fixture.geometry.origin_m[0]
        assert core.tank.stats.underflows == 0 or law is TankLaw.PAPER
    assert offsets[TankLaw.PAPER] < 2e-4  # the paper's fixture went all the way to the points
    assert margins[TankLaw.PAPER] < -1e-3  # and created energy doing it
    assert margins[TankLaw.PORT] >= -MARGIN_TOL_J
    assert offsets[TankLaw.PORT] > offsets[TankLaw.PAPER]  # ours held the motion it could not pay


def test_stale_inputs_give_a_zero_command():
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    tm = TeleopMap()
    meter = PortMeter()
    s = PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, DT)
    args = (np.zeros(3), np.zeros(3), False, np.zeros(3), tm)
    for i in range(1000):
        core.step(EngineInputs(i * 0.005, Mode.POSE, False, meter.add(s), *args))
    out = core.step(EngineInputs(5.0, Mode.POSE, False, meter.add(s), *args))
    assert out.command.stiffness_n_per_m > 0
    out = core.step(EngineInputs(5.005, Mode.POSE, False, meter.add(s), *args, inputs_fresh=False))
    assert out.command.stiffness_n_per_m == 0.0 and out.state.last_error == "inputs stale"
    assert out.state.phase is Phase.ACTIVE


def test_a_master_restart_gives_a_zero_command_and_rebaselines_the_tank():
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=LineFixture(np.zeros(3), np.eye(3), 0.1))
    tm = TeleopMap()
    args = (np.zeros(3), np.zeros(3), False, np.zeros(3), tm)
    meter = PortMeter()
    s = PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, DT)
    for i in range(1000):
        out = core.step(EngineInputs(i * 0.005, Mode.POSE, False, meter.add(s), *args))
    assert out.command.stiffness_n_per_m > 0.0
    fresh = PortMeter()  # the master restarted: its tick count starts again
    out = core.step(EngineInputs(5.0, Mode.POSE, False, fresh.add(s), *args))
    assert out.command.stiffness_n_per_m == 0.0
    assert out.state.last_error == "master restarted"
    assert core.tank.stats.restarts == 1
    out = core.step(EngineInputs(5.005, Mode.POSE, False, fresh.add(s), *args))
    assert out.state.last_error == ""  # and it carries on from the new baseline
    # A restart the tick count cannot show: the new master ran 2000 ticks before its
    # first report reached the engine (past the 2 the old meter was at). Its meter id
    # tells.
    later = PortMeter()
    for _ in range(1999):
        later.add(s)
    out = core.step(EngineInputs(5.01, Mode.POSE, False, later.add(s), *args))
    assert out.command.stiffness_n_per_m == 0.0
    assert out.state.last_error == "master restarted"
    assert core.tank.stats.restarts == 2


def test_a_master_whose_joints_cut_the_fixture_caps_the_engine_at_what_it_renders():
    # Review finding: when the master's joint limits let only α of the fixture through,
    # α recovering was a stiffness step no tank saw. Told α once, the engine asks exactly
    # α k, holds that ceiling for 0.1 s (20 VF ticks; it chattered without), then raises k
    # through its own (gated) tracking law. Exact to 1e-9 N/m.

    from services.vf_engine.saturation_cap import SaturationCap

    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)

    def run(law: TankLaw) -> list[float]:
        core = VFEngineCore(STIFF_AT_ONCE.model_copy(update={"tank_law": law}), initial_line=line)
        meter, ks = PortMeter(), []
        x = np.array([0.0, 0.0, -0.004])  # in contact, on the line
        f = np.array([0.0, 0.0, 2.0])
        for k in range(2000):
            report = meter.add(PortSample(x, np.zeros(3), 0.0, 0.0, 0.005))
            inp = EngineInputs(
                k * 0.005, Mode.POSE, False, report, np.zeros(3), tm.to_slave(x), True, f, tm
            )
            if k == 1000:  # 5 s in: faded in, at K_max; one report of a cut to α = 0.25
                inp = dataclasses.replace(inp, master_cut_stiffness_n_per_m=0.25 * 600.0)
            ks.append(core.step(inp).command.stiffness_n_per_m)
        return ks

    ks = run(TankLaw.PORT)
    k_full = STIFF_AT_ONCE.k_max_n_per_m
    hold = round(SaturationCap().hold_s / 0.005)  # VF ticks
    assert abs(ks[999] - k_full) < 1e-9
    assert abs(ks[1000] - 0.25 * k_full) < 1e-9  # exactly α k, at once
    assert all(abs(k - 0.25 * k_full) < 1e-9 for k in ks[1000 : 1000 + hold])  # held
    rise = np.diff(ks[1000 + hold - 1 : 1000 + hold + 40])
    assert ks[1000 + hold] > 0.25 * k_full and np.all(rise >= 0.0)  # then rises, gradually
    assert ks[1000 + hold] < 0.5 * k_full and abs(ks[-1] - k_full) < 1e-9
    # The baselines keep the laws as published: no cap.
    assert abs(run(TankLaw.NONE)[1000] - k_full) < 1e-9


def test_an_engine_restarted_on_an_empty_tank_renders_again():
    # The predecessor's tank (kept by the master) was at ε: the new engine goes on from ε,
    # not from a full tank, and renders again once the hand moves: the charging damper
    # refills the tank from the hand's motion (in contact, 2 ± 2 mm (master) beside the
    # line). Before it, a tank left at ε stayed at 0 N/m for good, and restarts were
    # given 0.05 mJ above ε that no port paid in.
    x, v = _beside_the_line(6000, along_m=0.0)
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(STIFF_AT_ONCE, initial_line=line, restarted=True)
    core.tank.inherit(STIFF_AT_ONCE.tank_lower_j)  # as step() does with the master's echo
    assert core.tank.energy_j == STIFF_AT_ONCE.tank_lower_j  # not full again, no gift
    ledger, states = drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False)
    assert max(s.k_n_per_m for s in states) > 100.0  # [N/m]
    assert min(s.tank_energy_j for s in states) >= STIFF_AT_ONCE.tank_lower_j - 1e-12
    assert ledger.margin_min_j >= -MARGIN_TOL_J


@pytest.mark.parametrize(
    ("restarted", "predecessor_j", "expected"),
    [
        (False, None, "full"),  # a first start: the tank of the configuration, full
        (True, None, "floor"),  # master restarted too: the predecessor's tank is lost
        (True, 0.006, 0.006),  # the master kept it: go on from it
        (False, 0.006, 0.006),  # (a restart not told by the supervisor: the echo says it)
    ],
)
def test_a_restarted_engine_whose_predecessors_tank_is_lost_starts_at_the_floor(
    restarted, predecessor_j, expected
):
    # Review finding: an engine restarted together with the master started full, giving
    # the fixture up to T̄ − ε = 8 mJ it never took in.
    tm = TeleopMap(scale=0.2)
    core = VFEngineCore(STIFF_AT_ONCE, restarted=restarted)
    report = PortMeter().add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.005))
    inp = EngineInputs(
        0.0, Mode.OFF, False, report, np.zeros(3), tm.to_slave(np.zeros(3)), False,
        np.zeros(3), tm, predecessor_tank_j=predecessor_j,
    )  # fmt: skip
    core.step(inp)
    want = {
        "full": STIFF_AT_ONCE.tank_upper_j,
        "floor": STIFF_AT_ONCE.tank_lower_j,
    }.get(expected, expected)
    assert abs(core.tank.energy_j - want) < 1e-15  # [J]


def test_an_empty_tank_at_zero_stiffness_refills_through_its_charging_damper():
    # Constructed: the tank at ε and the stiffness at 0 (a fixture faded out with the tool
    # on it, the next fading in away from it), the hand 2 ± 2 mm (master) off the line,
    # moving along it. Without the charging damper nothing could ever pay for the first
    # N/m: the port law fills the tank only with what the port dissipates.
    x, v = _beside_the_line(8000)
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    empty = STIFF_AT_ONCE.model_copy(
        update={"tank_initial_j": STIFF_AT_ONCE.tank_lower_j, "pose_gain_position_per_s": 1e-3}
    )
    results = {}
    for charge in (0.0, empty.tank_charge_damping_n_s_per_m):
        config = empty.model_copy(update={"tank_charge_damping_n_s_per_m": charge})
        core = VFEngineCore(config, initial_line=line)
        ledger, states = drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False)
        results[charge] = (ledger, states, core)
    _, stuck, _ = results[0.0]
    assert max(s.k_n_per_m for s in stuck) == 0.0  # what the damper is for
    assert stuck[-1].k_desired_n_per_m == pytest.approx(600.0)
    ledger, states, core = results[empty.tank_charge_damping_n_s_per_m]
    assert states[-1].k_n_per_m > 500.0  # back at (near) K_max
    assert min(s.tank_energy_j for s in states) >= core.config.tank_lower_j - 1e-12
    assert core.tank.stats.underflows == 0
    assert ledger.margin_min_j >= -MARGIN_TOL_J


def test_the_charging_damper_stops_when_a_noisy_velocity_makes_it_drain_the_tank():
    # Review finding: a zero-order-hold damper fed a finite-difference velocity of noisy
    # positions does net work on the hand, and nothing gated the floor: with the hand
    # still (10 µm of position noise per axis, seed 0) the tank fell to 1 mJ below zero in
    # 6 s. Now the floor stops in the hold as soon as the tank falls under it with the
    # stiffness not rising; what drained before it stopped is bounded (here 3.2 µJ;
    # asserted below 10 µJ) and counted as an underflow, not hidden.
    n = 6000
    rng = np.random.default_rng(0)
    x = np.tile([0.007, 0.0, -0.004], (n, 1)) + rng.normal(0.0, 1e-5, (n, 3))
    v = np.vstack([np.zeros((1, 3)), np.diff(x, axis=0) / DT])  # backward differences
    tm = TeleopMap(scale=0.2)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    empty = STIFF_AT_ONCE.model_copy(update={"tank_initial_j": STIFF_AT_ONCE.tank_lower_j})
    core = VFEngineCore(empty, initial_line=line)
    ledger, states = drive(core, x, v, tm, lambda t: Mode.POSE, lambda t: False)
    tank = np.array([s.tank_energy_j for s in states])
    assert core.charger.stops == 1
    assert tank.min() > empty.tank_lower_j - 1e-5  # [J]
    assert np.all(np.diff(tank[len(tank) // 2 :]) == 0.0)  # stopped: nothing drains on
    assert ledger.margin_min_j >= -MARGIN_TOL_J  # the books stay exact either way


@pytest.mark.parametrize("tank_j", [0.002, 0.010])  # empty (charging), full (tracking lag)
def test_a_fixture_fading_out_never_renders_stiffer_than_when_the_fade_began(tank_j):
    # Review finding: (27) lagging a rising k_d went on rising towards the falling one
    # after mode off was chosen (18 → 43 N/m with the tank refilling, 52 → 59 N/m from the
    # lag alone). A fading fixture only weakens. Hand 2 ± 2 mm (master) beside the line.
    off_at = 0.6
    x, v = _beside_the_line(2000)
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    config = STIFF_AT_ONCE.model_copy(
        update={"tank_initial_j": tank_j, "pose_gain_position_per_s": 1e-3}
    )
    core = VFEngineCore(config, initial_line=line)

    def mode(tt: float) -> Mode:
        return Mode.POSE if tt < off_at else Mode.OFF

    _, states = drive(core, x, v, TeleopMap(scale=0.2), mode, lambda tt: False)
    ks = np.array([s.k_n_per_m for s in states])
    i = int(np.searchsorted([s.t_s for s in states], off_at))
    assert ks[i - 1] > 1.0  # the fixture was rendering when off was chosen
    assert ks[i:].max() <= ks[i - 1] + 1e-9  # [N/m]
    assert np.all(np.diff(ks[i:]) <= 1e-9)
