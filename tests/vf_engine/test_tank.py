"""The discrete energy tank: bounds, exact balance, and the baselines' behaviour."""

import math

import numpy as np
import pytest

from services.vf_engine.errors import InvalidInputError
from services.vf_engine.port import PortMeter, PortSample
from services.vf_engine.render import SpringLimits, render_fixture_force, spring_energy
from services.vf_engine.tank import EnergyTank, TankLaw, TankParams


class _Feed:
    """Meter samples and hand each report to the tank, as the master and engine do."""

    def __init__(self, tank):
        self.tank, self.meter = tank, PortMeter()

    def __call__(self, x, f, v=0.0, p=0.0):
        s = PortSample(np.asarray(x, float), np.asarray(f, float), v, p, 0.001)
        self.tank.account(self.meter.add(s))


def test_stale_or_repeated_reports_are_ignored():
    tank = EnergyTank(params=TankParams(initial_j=0.005))
    meter = PortMeter()
    r0 = meter.add(PortSample(np.zeros(3), np.array([1.0, 0, 0]), 0.0, 0.0, 0.001))
    r1 = meter.add(PortSample(np.array([0.001, 0, 0]), np.zeros(3), 0.0, 0.0, 0.001))
    tank.account(r0)
    tank.account(r1)
    tank.account(r1)
    tank.account(r0)
    assert tank.energy_j == pytest.approx(0.004, abs=1e-15)


def test_dropped_reports_lose_no_energy():
    # Seed 6: the tank fed every 7th report ends where the tank fed all of them, to 1e-15 J,
    # when nothing is discarded above T̄.
    rng = np.random.default_rng(6)
    full, sparse = (
        EnergyTank(params=TankParams(initial_j=0.006)),
        EnergyTank(params=TankParams(initial_j=0.006)),
    )
    meter = PortMeter()
    for k in range(701):
        r = meter.add(
            PortSample(
                rng.normal(scale=1e-3, size=3), rng.normal(scale=1e-3, size=3), 0.0, 0.0, 0.001
            )
        )
        full.account(r)
        if k % 7 == 0:
            sparse.account(r)
    assert full.stats.discarded_j == 0.0
    assert sparse.energy_j == pytest.approx(full.energy_j, abs=1e-15)


def test_starts_full_and_validates_thresholds():
    assert EnergyTank().energy_j == 0.01
    with pytest.raises(InvalidInputError, match="lower_j"):
        TankParams(upper_j=0.001, lower_j=0.002)
    with pytest.raises(InvalidInputError, match="initial_j"):
        TankParams(initial_j=0.5)


def test_port_law_is_an_exact_energy_balance():
    # A spring stretched while the user pulls: energy moves from the user into V, not T.
    tank = EnergyTank(params=TankParams(initial_j=0.005))
    feed = _Feed(tank)
    feed([0, 0, 0], [1.0, 0, 0], v=0.0)
    feed([0.001, 0, 0], [0.0, 0, 0], v=0.0005)
    # T1 = T0 + V0 − V1 − f0·Δx = 0.005 + 0 − 0.0005 − 0.001
    assert tank.energy_j == pytest.approx(0.005 - 0.0005 - 0.001, abs=1e-15)
    assert tank.stats.port_work_j == pytest.approx(0.001, abs=1e-15)


def test_port_law_discards_above_upper_threshold():
    tank = EnergyTank()
    feed = _Feed(tank)
    feed([0, 0, 0], [-1.0, 0, 0])
    feed([0.001, 0, 0], [0, 0, 0])  # the user did 1 mJ of work on it
    assert tank.energy_j == 0.01
    assert tank.stats.discarded_j == pytest.approx(0.001, abs=1e-15)


def test_underflow_is_counted_not_hidden():
    tank = EnergyTank(params=TankParams(initial_j=0.0025))
    feed = _Feed(tank)
    feed([0, 0, 0], [1.0, 0, 0])
    feed([0.001, 0, 0], [0, 0, 0])
    assert tank.energy_j < 0.002 and tank.stats.underflows == 1


def test_an_underflow_is_counted_once_a_tick_whatever_the_law_pays_in_it():
    # Review finding: the paper's law observed the tank after the report and again after
    # the stiffness payment the engine makes every tick, so a tick below ε counted twice
    # (298 ticks reported as 592). Five ticks below ε: five underflows.
    tank = EnergyTank(params=TankParams(initial_j=0.0025), law=TankLaw.PAPER)
    meter = PortMeter()
    for i in range(6):  # as the engine: each tick accounts its report, then pays
        s = PortSample(np.array([0.001 * i, 0, 0]), np.zeros(3), 0.0, 0.0, 0.001)
        tank.account(meter.add(s))
        tank.on_stiffness_change(0.5 * 0.003**2, 100.0)  # 0.45 mJ each tick
    assert tank.energy_j < 0.002
    below_ticks = 5  # 2.5 mJ − 0.45 mJ a tick: below ε from the second tick on
    assert tank.stats.underflows == below_ticks


def test_paper_law_harvests_damping_and_pays_stiffness_only():
    tank = EnergyTank(params=TankParams(initial_j=0.004), law=TankLaw.PAPER)
    feed = _Feed(tank)
    feed([0, 0, 0], [0, 0, 0], p=2.0)
    feed([0.01, 0, 0], [5.0, 0, 0])  # port work is ignored by this law
    assert tank.energy_j == pytest.approx(0.004 + 2.0 * 0.001, abs=1e-15)
    tank.on_stiffness_change(0.5 * 0.01**2, 20.0)  # ½ x̃ᵀ ΔK x̃ = 1 mJ
    assert tank.energy_j == pytest.approx(0.005, abs=1e-15)
    assert tank.budget_j() == math.inf


def test_saturated_spring_energy_is_the_potential_of_the_applied_force():
    # Finite-difference check, h = 1e-7 m, tolerance 1e-5 N: −dV/dρ equals the force.
    lim = SpringLimits(max_spring_force_n=3.0)
    for k in (100.0, 600.0):
        for rho in (0.001, 0.004, 0.01, 0.02):
            h = 1e-7
            dv = (spring_energy(k, rho + h, 3.0) - spring_energy(k, rho - h, 3.0)) / (2 * h)
            f = render_fixture_force(
                np.zeros(3), np.zeros(3), np.array([rho, 0, 0]), np.eye(3), k, 1.5, lim
            )
            assert dv == pytest.approx(np.linalg.norm(f.force_n), abs=1e-5)


def test_render_damping_only_dissipates_and_respects_limits():
    lim = SpringLimits(max_spring_force_n=2.0, max_damping_force_n=1.0)
    rng = np.random.default_rng(4)
    for _ in range(200):
        x, xd, v = rng.normal(scale=0.02, size=(3, 3))
        P = np.diag(rng.integers(0, 2, size=3).astype(float))
        r = render_fixture_force(x, v, xd, P, rng.uniform(0, 600), 1.5, lim)
        assert r.damping_power_w >= 0.0
        assert np.linalg.norm(r.force_n) <= 3.0 + 1e-12
        assert np.allclose((np.eye(3) - P) @ r.force_n, 0.0)  # free axes get no force


def test_a_restarted_master_is_a_new_baseline_even_past_the_last_tick_count():
    # The first meter reaches 10 ticks; a restarted master's meter, 50 ticks in (it ran
    # while the engine was away), has its own sums: their difference with the first
    # meter's is no energy at all. The tank re-baselines and counts a restart; the next
    # report of the new meter is accounted from its own baseline. Exact to 1e-15 J.
    tank = EnergyTank(params=TankParams(initial_j=0.005))
    old, new = PortMeter(), PortMeter()
    assert old.meter_id != new.meter_id
    for _ in range(10):
        tank.account(old.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.001)))
    for k in range(50):  # the new meter's sums: 0.5 N over −1 mm per tick, −24.5 mJ
        r = new.add(PortSample(np.array([-1e-3 * k, 0, 0]), np.array([0.5, 0, 0]), 0.0, 0.0, 0.001))
    tank.account(r)
    assert tank.stats.restarts == 1
    assert tank.energy_j == pytest.approx(0.005, abs=1e-15)
    # One more tick of the new meter: 0.5 N along −x over −1 mm gives the master
    # f·Δx = −0.5 mJ, i.e. the operator pushed 0.5 mJ into the tank.
    tank.account(new.add(PortSample(np.array([-0.050, 0, 0]), np.zeros(3), 0.0, 0.0, 0.001)))
    assert tank.energy_j == pytest.approx(0.0055, abs=1e-15)


def test_a_late_report_of_the_same_meter_is_ignored_not_a_restart():
    # r0 arrives after r1 (reordered): ignored; r2 is then accounted from r1, so the
    # work between r0 and r1 (1 N over 1 mm) is taken once, not twice. Exact to 1e-15 J.
    tank = EnergyTank(params=TankParams(initial_j=0.005))
    meter = PortMeter()
    r0 = meter.add(PortSample(np.zeros(3), np.array([1.0, 0, 0]), 0.0, 0.0, 0.001))
    r1 = meter.add(PortSample(np.array([0.001, 0, 0]), np.zeros(3), 0.0, 0.0, 0.001))
    r2 = meter.add(PortSample(np.array([0.002, 0, 0]), np.zeros(3), 0.0, 0.0, 0.001))
    for r in (r0, r1, r0, r2):
        tank.account(r)
    assert tank.stats.restarts == 0
    assert tank.energy_j == pytest.approx(0.004, abs=1e-15)


def test_a_spring_loaded_at_a_new_baseline_is_paid_for_not_credited_for_free():
    # Review finding: a restarted master's first report, with the spring already loaded
    # (V = 5 mJ), was a free baseline; the spring relaxing then credited the tank 5 mJ it
    # never paid. Now the baseline's V is debited, and the relaxation only pays it back.
    # Exact sums, tolerance 1e-15 J.
    tank = EnergyTank(params=TankParams(initial_j=0.006))
    first, second = PortMeter(), PortMeter()  # two meter ids: a restart
    tank.account(first.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.001)))
    tank.account(second.add(PortSample(np.zeros(3), np.zeros(3), 0.005, 0.0, 0.001)))
    assert tank.stats.restarts == 1
    assert tank.energy_j == pytest.approx(0.001, abs=1e-15)
    tank.account(second.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.001)))
    assert tank.energy_j == pytest.approx(0.006, abs=1e-15)  # S = V + T unchanged


def test_the_damper_energy_is_metered_over_the_interval_it_acted():
    # Review finding: the power held from one tick was multiplied by the previous tick's
    # period; one late tick (3 ms) metered 1 mJ of a 3 mJ dissipation. Tolerance 1e-15 J.
    meter = PortMeter()
    meter.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 1.0, 0.001))
    r = meter.add(PortSample(np.zeros(3), np.zeros(3), 0.0, 1.0, 0.003))
    assert r.dissipated_j == pytest.approx(0.003, abs=1e-15)


def test_an_initial_tank_energy_outside_its_bounds_is_rejected_naming_the_fields():
    from pydantic import ValidationError

    from services.vf_engine.config import EngineConfig

    with pytest.raises(ValidationError, match=r"tank_initial_j = 0.5 is out of range"):
        EngineConfig(tank_initial_j=0.5)


@pytest.mark.parametrize(
    ("law", "predecessor_j", "expected_j"),
    [
        (TankLaw.PORT, 0.004, 0.004),  # goes on from the engine it replaces
        (TankLaw.PORT, 0.002, 0.002),  # at ε: stays there (the charging damper refills it)
        (TankLaw.PORT, 0.001, 0.002),  # never below ε
        (TankLaw.PORT, 0.5, 0.010),  # never above what a tank can hold
        (TankLaw.PAPER, 0.003, 0.003),
        (TankLaw.NONE, 0.003, 0.0),  # no tank, nothing to inherit
    ],
)
def test_a_restarted_engine_goes_on_from_its_predecessors_tank(law, predecessor_j, expected_j):
    # Review finding: each restart of the engine started a full tank again, up to
    # T̄ − ε = 8 mJ that no port paid in. Exact to 1e-15 J.
    tank = EnergyTank(law=law)
    tank.inherit(predecessor_j)
    assert tank.energy_j == pytest.approx(expected_j, abs=1e-15)


def _loaded_spring_report(spring_j: float):  # type: ignore[no-untyped-def]
    """A master's port report after 3 s of metering, its spring holding ``spring_j`` [J]."""
    meter = PortMeter()
    for _ in range(3000):
        sample = PortSample(np.array([0.013, 0.0, -0.004]), np.zeros(3), spring_j, 0.0, 0.001)
        report = meter.add(sample)
    return report


@pytest.mark.parametrize("predecessor_j", [0.010, 0.005])
def test_a_successor_does_not_pay_again_for_the_spring_its_predecessor_paid_for(predecessor_j):
    # Review finding: the new engine's first report charged the spring the master still
    # rendered from the predecessor's last command, then capped the tank by the
    # predecessor's, which was already net of that spring: 16 mJ paid twice, the tank at
    # −6 mJ and an underflow counted. Exact to 1e-15 J.
    tank = EnergyTank()
    tank.inherit(predecessor_j)
    tank.account(_loaded_spring_report(0.016))
    assert tank.energy_j == pytest.approx(predecessor_j, abs=1e-15)
    assert tank.stats.underflows == 0


def test_a_tank_whose_predecessor_is_lost_pays_for_a_loaded_spring():
    # Nobody is known to have paid for it: charged, from the floor (ε); the tank is then
    # below ε, and says so.
    tank = EnergyTank()
    tank.inherit_lost()
    tank.account(_loaded_spring_report(0.001))
    assert tank.energy_j == pytest.approx(tank.params.lower_j - 0.001, abs=1e-15)
    assert tank.stats.underflows == 1


def test_a_first_engine_pays_for_a_spring_already_loaded():
    tank = EnergyTank()
    tank.account(_loaded_spring_report(0.004))
    assert tank.energy_j == pytest.approx(tank.params.upper_j - 0.004, abs=1e-15)
