"""Clocks, the sensor's bandwidth, the runner's tick order, ground truth and fault handling.

No timing is asserted (speed lives in bench/sim.py): the real-time tests check bookkeeping.
Tolerances: sensor step response = 1 − (1 − α)^k exactly (1e-12) with α = 1 − e^(−2π f_c dt);
truth snapshot equals the recorded row bitwise.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pytest

from hal.interfaces import Arm, Clock, FootPedals, ForceSensor, OperatingState, PedalState
from hal.models import fk_tool
from hal.mujoco import (
    LockstepClock,
    RealTimeClock,
    Scenario,
    SimRunner,
    SimulationFaultError,
    TrocarSensorModel,
)
from hal.mujoco.scenario import SensorSetup


def test_lockstep_clock() -> None:
    clock = LockstepClock(0.001)
    clock.advance(1500)
    assert clock.now_s() == 1500 * 0.001
    clock.reset()
    assert clock.now_s() == 0.0
    with pytest.raises(ValueError, match="dt_s"):
        LockstepClock(float("nan"))


def test_sensor_bandwidth_is_first_order() -> None:
    setup = SensorSetup(noise_sigma_n=0.0, bias_n=(0.0, 0.0, 0.0), bandwidth_hz=50.0)
    sensor = TrocarSensorModel(setup, 0.001, np.random.default_rng(0))
    alpha = 1.0 - math.exp(-2.0 * math.pi * 50.0 * 0.001)
    step = np.array([1.0, -2.0, 0.5])
    for k in range(1, 40):
        reading = sensor.update(step, k * 0.001)
        np.testing.assert_allclose(reading, step * (1.0 - (1.0 - alpha) ** k), atol=1e-12)
    assert sensor.t_s == 39 * 0.001


def test_sensor_noise_blocks_equal_sample_by_sample_draws() -> None:
    setup = SensorSetup(noise_sigma_n=0.5, bias_n=(0.0, 0.0, 0.0))
    sensor = TrocarSensorModel(setup, 0.001, np.random.default_rng(5))
    readings = np.array([sensor.update(np.zeros(3), 0.0).copy() for _ in range(5000)])
    reference = np.random.default_rng(5)
    expected = np.array([0.5 * reference.standard_normal(3) for _ in range(5000)])
    # The filter of a zero force stays exactly zero, so readings are the noise alone.
    np.testing.assert_array_equal(readings, expected)


def test_real_time_clock_counts_periods_and_misses() -> None:
    clock = RealTimeClock(period_s=0.001)
    clock.start()
    for _ in range(20):
        assert clock.wait_next() >= 0.0
    stats = clock.stats()
    assert stats.periods == 20
    misses_before = stats.deadline_misses
    time.sleep(0.0045)  # an overrun of more than four periods
    clock.wait_next()
    assert clock.stats().deadline_misses >= misses_before + 4


def test_run_realtime_ticks_the_world(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    stats = runner.run_realtime(30)
    assert stats.periods == 30
    assert runner.world.tick == 30


def test_tick_order_and_truth(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario, record_ticks=10)
    seen = []

    def controller(r: SimRunner) -> None:
        # The controller sees the state at t_k, with the hand force of this tick applied.
        seen.append((r.world.tick, r.time_s, r.world.hand_force_n.copy()))

    runner.run_lockstep(10, controller)
    assert [s[0] for s in seen] == list(range(10))
    log = runner.truth_log
    assert log is not None and log.count == 11
    np.testing.assert_array_equal(log["t_s"], np.arange(11) * static_scenario.dt_s)
    np.testing.assert_array_equal(log["hand_force_n"][1:], np.array([s[2] for s in seen]))
    truth = runner.truth()
    assert truth.tick == 10
    np.testing.assert_array_equal(truth.mtm_tool_pose[:3, 3], log["mtm_tool_position_m"][-1])
    np.testing.assert_array_equal(truth.psm_q, log["psm_q"][-1])
    np.testing.assert_array_equal(truth.sensor_force_n, log["sensor_force_n"][-1])
    with pytest.raises(IndexError, match="full"):
        runner.run_lockstep(1)


def test_reset_replays_the_physics(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    runner.run_lockstep(300)
    first = runner.world.data.qpos.copy()
    runner.reset()
    assert runner.time_s == 0.0
    runner.run_lockstep(300)
    np.testing.assert_array_equal(runner.world.data.qpos, first)


def test_instability_is_a_fault(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    runner.world.data.qvel[runner.world.psm.dof_slice] = 1e12
    with pytest.raises(SimulationFaultError, match="unstable"):
        runner.run_lockstep(5)
    assert runner.psm.operating_state() is OperatingState.FAULT


def test_hand_force_acts_at_the_handle_point(static_scenario: Scenario) -> None:
    # xfrc_applied acts at the body's centre of mass; the world adds the moment so the
    # generalised force equals Jᵀ f at the tool point (where the MTM's last four axes meet).
    runner = SimRunner(static_scenario)
    world, m, d = runner.world, runner.world.model, runner.world.data
    f_base = np.array([1.5, -2.0, 0.7])
    world.set_hand_force(f_base)
    body, site = world.mtm.tool_body, world.mtm.tool_site
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacBodyCom(m, d, jacp, jacr, body)
    applied = jacp.T @ d.xfrc_applied[body, :3] + jacr.T @ d.xfrc_applied[body, 3:]
    mujoco.mj_jacSite(m, d, jacp, None, site)
    expected = jacp.T @ (world.mtm.rotation_base_to_world @ f_base)
    np.testing.assert_allclose(applied, expected, atol=1e-12)
    wrist = np.arange(m.nv)[world.mtm.dof_slice][3:]
    assert np.abs(applied[wrist]).max() < 1e-12  # no moment about the wrist axes


def test_devices_implement_the_hal_protocols(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    arms: list[Arm] = [runner.mtm, runner.psm]
    sensor: ForceSensor = runner.force_sensor
    pedals: FootPedals = runner.pedals
    clock: Clock = runner.world.clock
    with runner:
        for arm in arms:
            js = arm.measured_js()
            assert js.position.shape == js.velocity.shape == js.effort.shape
            assert arm.measured_cp().rotation.shape == (3, 3)
        t, force = sensor.measured_cf()
        assert t == clock.now_s() and force.shape == (3,)
        assert pedals.coag() is PedalState.RELEASED and pedals.operator_present()


def test_measured_poses_and_twists_are_the_dh_tool_frames(static_scenario: Scenario) -> None:
    # MTM: DH frame 7 in frame 0; PSM: DH frame 6 · tool-tip rotation in frame 0 (1e-9).
    # Twist: finite difference of the pose over one 1e-7 s Euler step (1e-5 relative).
    runner = SimRunner(static_scenario)
    world = runner.world
    rng = np.random.default_rng(11)
    with runner:
        for arm, plant in ((runner.mtm, world.mtm), (runner.psm, world.psm)):
            for _ in range(20):
                margin = 0.05 * (plant.qmax - plant.qmin)
                q = rng.uniform(plant.qmin + margin, plant.qmax - margin)
                plant.qpos[:] = q
                mujoco.mj_kinematics(world.model, world.data)
                cp = arm.measured_cp()
                T = fk_tool(plant.desc, q)
                np.testing.assert_allclose(cp.position_m, T[:3, 3], atol=1e-9)
                np.testing.assert_allclose(cp.rotation, T[:3, :3], atol=1e-9)
            qd = rng.normal(size=plant.n)
            plant.qvel[:] = qd
            mujoco.mj_forward(world.model, world.data)
            _, linear, _ = arm.measured_cv()
            h = 1e-7
            ahead = fk_tool(plant.desc, plant.qpos + h * qd)[:3, 3]
            finite_difference = (ahead - fk_tool(plant.desc, plant.qpos.copy())[:3, 3]) / h
            np.testing.assert_allclose(linear, finite_difference, rtol=1e-5, atol=1e-7)
