"""A known press of the PSM tool on the phantom reads back on the trocar sensor.

The tool is driven straight down with servo_jp onto the (motionless) phantom and held; the
last 0.5 s (500 samples) are compared. Seed 7. Tolerances: true normal force = stiffness ·
surface displacement within 1 % (static spring), ≈ 1 N within 10 %; indentation 2–6 mm and
= F/k within 0.2 mm (the stiff contact adds ~50 µm/N); tangential force < 2 % of the normal;
sensor − bias − true: mean within 4 σ/√500 per axis, standard deviation σ within 15 %,
every sample within 5 σ.
"""

from __future__ import annotations

import numpy as np

from hal.mujoco import Scenario, SimRunner

SEED = 7
DEPTH_FOR_1N_M = 0.018 + 1.0 / 300.0  # tip 18 mm above contact, then 1 N at 300 N/m


def _press(scenario: Scenario, depth_m: float) -> tuple[SimRunner, np.ndarray, np.ndarray]:
    """Ramp the insertion by depth_m over 1 s, hold 1 s; (runner, true, sensed) of the last
    500 ticks, PSM base frame."""
    runner = SimRunner(scenario.model_copy(update={"seed": SEED}))
    runner.connect()
    q = np.array(scenario.psm.q0)
    q0_insertion = q[2]
    true, sensed = [], []
    for k in range(2000):
        q[2] = q0_insertion + depth_m * min(1.0, k / 1000)
        runner.psm.servo_jp(q)
        runner.tick()
        if k >= 1500:
            true.append(runner.world.contact_force_n.copy())
            sensed.append(runner.force_sensor.measured_cf()[1])
    return runner, np.array(true), np.array(sensed)


def test_one_newton_press_indents_a_few_mm(static_scenario: Scenario) -> None:
    runner, true, _ = _press(static_scenario, DEPTH_FOR_1N_M)
    world = runner.world
    R = world.psm.rotation_base_to_world
    f_world = R @ true.mean(axis=0)
    normal = f_world[2]  # the phantom's normal is world +z; the tissue pushes the tool up
    k = static_scenario.phantom.stiffness_n_per_m
    assert abs(normal - 1.0) < 0.1
    assert abs(normal - k * -world.surface_displacement_m()) < 0.01 * normal
    assert np.hypot(f_world[0], f_world[1]) < 0.02 * normal
    tip_world = R @ world.psm.tool_position_in_base() + world.psm.base_position_m
    tip_bottom = tip_world[2] - static_scenario.psm.tool_tip_radius_m
    indentation = world.phantom_position_m[2] - tip_bottom
    assert 0.002 < indentation < 0.006
    assert abs(indentation - normal / k) < 2e-4


def test_sensor_reads_the_true_force_within_its_noise(static_scenario: Scenario) -> None:
    _, true, sensed = _press(static_scenario, DEPTH_FOR_1N_M)
    sigma = static_scenario.sensor.noise_sigma_n
    residual = sensed - np.array(static_scenario.sensor.bias_n) - true  # (500, 3)
    assert np.all(np.abs(residual.mean(axis=0)) < 4 * sigma / np.sqrt(len(residual)))
    assert np.all(np.abs(residual.std(axis=0) / sigma - 1.0) < 0.15)
    assert np.abs(residual).max() < 5 * sigma
    assert np.linalg.norm(true.mean(axis=0)) > 0.9  # it really was pressing


def test_no_contact_reads_bias_and_noise_only(static_scenario: Scenario) -> None:
    _, true, sensed = _press(static_scenario, 0.0)
    assert np.all(true == 0.0)
    sigma = static_scenario.sensor.noise_sigma_n
    mean = sensed.mean(axis=0) - np.array(static_scenario.sensor.bias_n)
    assert np.all(np.abs(mean) < 4 * sigma / np.sqrt(len(sensed)))


def test_deep_press_bottoms_out_on_the_support(static_scenario: Scenario) -> None:
    # 25 mm into a 20 mm slab: the surface stops at the support (95 % of the thickness,
    # within 1 mm), the force exceeds twice the slab's spring force there, and the PSM's
    # insertion effort saturates at ftmax without reaching the setpoint.
    runner, true, _ = _press(static_scenario, 0.018 + 0.025)
    world = runner.world
    thickness = static_scenario.phantom.size_m[2]
    k = static_scenario.phantom.stiffness_n_per_m
    displacement = -world.surface_displacement_m()
    assert abs(displacement - 0.95 * thickness) < 1e-3
    normal = (world.psm.rotation_base_to_world @ true.mean(axis=0))[2]
    assert normal > 2.0 * k * displacement
    assert world.psm.applied_effort[2] == world.psm.ftmax[2]
