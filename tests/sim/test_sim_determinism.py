"""Lockstep runs are deterministic: the same seed gives bitwise-equal streams, another seed
gives other sensor noise (and other tremor and wander).

Run: default scenario (phantom heaving), 1500 ticks, the MTM gravity-compensated, the PSM
pressing on the phantom through servo_jp. Seeds 3 (twice) and 4. Tolerances: exact equality
of every recorded array for the same seed; for seed 4 the sensor-noise stream differs at
every tick, and its standard deviation is σ within 10 % for both seeds.
"""

from __future__ import annotations

import numpy as np

from hal.mujoco import GravityCompensation, Scenario, SimRunner

TICKS = 1500


def _run(scenario: Scenario, seed: int) -> dict[str, np.ndarray]:
    runner = SimRunner(scenario.model_copy(update={"seed": seed}), record_ticks=TICKS)
    gravity = GravityCompensation(runner.world, runner.mtm.name)
    q = np.array(scenario.psm.q0)
    insertion0 = q[2]

    def controller(r: SimRunner) -> None:
        r.mtm.servo_jf(gravity.torque(r.mtm.measured_js().position))
        q[2] = insertion0 + 0.0215 * min(1.0, r.world.tick / 1000)
        r.psm.servo_jp(q)

    with runner:
        runner.run_lockstep(TICKS, controller)
    log = runner.truth_log
    assert log is not None
    return log.arrays()


def test_same_seed_same_streams_other_seed_other_noise(default_scenario: Scenario) -> None:
    a, b, c = _run(default_scenario, 3), _run(default_scenario, 3), _run(default_scenario, 4)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert np.linalg.norm(a["contact_force_n"][-1]) > 0.5  # the streams include a press
    bias = np.array(default_scenario.sensor.bias_n)
    noise_a = a["sensor_force_n"][1:] - bias - a["contact_force_n"][1:]
    noise_c = c["sensor_force_n"][1:] - bias - c["contact_force_n"][1:]
    assert np.all(np.any(noise_a != noise_c, axis=1))
    sigma = default_scenario.sensor.noise_sigma_n
    # the sensor's 200 Hz bandwidth lags the changing true force a little: use the hold part
    for noise in (noise_a[1200:], noise_c[1200:]):
        assert np.all(np.abs(noise.std(axis=0) / sigma - 1.0) < 0.1)
    assert not np.array_equal(a["hand_force_n"], c["hand_force_n"])  # tremor, wander phases
