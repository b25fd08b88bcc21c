"""The PSM's joint PID tracks servo_jp like the dVRK's: a joint step settles, a streamed
trajectory is followed, and the effort never exceeds ftmax.

Motionless phantom, tool in free space. Tolerances: a step (yaw, pitch 0.1 rad; insertion
20 mm; roll 0.5 rad; wrist 0.2 rad) is within 2 % of its size from 0.4 s on, overshoot
< 20 %, the other joints within 1 mrad / 0.1 mm of their setpoints; a 1 Hz sine streamed at
1 kHz (yaw 0.1 rad, insertion 10 mm) is tracked within 2 mrad / 0.2 mm after 0.5 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hal.mujoco import Scenario, SimRunner

STEPS = [(0, 0.1), (1, -0.1), (2, 0.02), (3, 0.5), (4, 0.2), (5, -0.2)]


@pytest.mark.parametrize(("joint", "step"), STEPS)
def test_joint_step_settles(static_scenario: Scenario, joint: int, step: float) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    runner.run_lockstep(300)  # settle the hold (integral takes the gravity load)
    setpoint = runner.psm.measured_js().position.copy()
    setpoint[joint] += step
    sent = runner.psm.servo_jp(setpoint)
    assert not sent.clamped
    start = setpoint[joint] - step
    trajectory, efforts = [], []
    for _ in range(800):
        runner.tick()
        js = runner.psm.measured_js()
        trajectory.append((js.position[joint] - start) / step)
        efforts.append(np.abs(js.effort))
    response = np.array(trajectory)
    assert response.max() - 1.0 < 0.2
    assert np.abs(response[400:] - 1.0).max() < 0.02
    others = np.abs(runner.psm.measured_js().position - setpoint)
    others[joint] = 0.0
    tolerance = np.where(np.arange(6) == 2, 1e-4, 1e-3)
    assert np.all(others < tolerance)
    assert np.all(np.array(efforts) <= runner.world.psm.ftmax)


def test_streamed_sine_is_tracked(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    q0 = np.array(static_scenario.psm.q0)
    amplitude = np.array([0.1, 0.0, 0.01, 0.0, 0.0, 0.0])
    errors = []
    for k in range(1500):
        target = q0 + amplitude * math.sin(2.0 * math.pi * 1.0 * k * runner.world.dt_s)
        if k >= 500:
            errors.append(np.abs(runner.psm.measured_js().position - target))
        runner.psm.servo_jp(target)
        runner.tick()
    worst = np.array(errors).max(axis=0)
    assert worst[0] < 2e-3
    assert worst[2] < 2e-4


def _yaw_ramp_with_stall(scenario: Scenario, stall: bool) -> np.ndarray:
    """Yaw efforts (400,) [N m] of a 0.5 rad/s yaw ramp streamed at 1 kHz for 0.15 s, then
    a constant setpoint streamed; with ``stall`` the stream stops at 0.2 s for 40 ms under
    a hold (the server's watchdog) before it resumes, at the same setpoint."""
    runner = SimRunner(scenario)
    runner.connect()
    q0 = np.array(scenario.psm.q0)
    q = q0.copy()
    efforts = []
    for k in range(400):
        t = k * runner.world.dt_s
        if k < 150:
            q = q0 + np.array([0.5 * t, 0.0, 0.0, 0.0, 0.0, 0.0])
        if stall and 200 <= k < 240:
            if k == 200:
                runner.psm.hold()
        else:
            runner.psm.servo_jp(q)
        runner.tick()
        efforts.append(runner.psm.measured_js().effort[0])
    return np.array(efforts)


def test_a_stream_resuming_after_a_hold_does_not_kick_the_motor(static_scenario: Scenario) -> None:
    # The hold keeps the setpoint at rest and the resumed stream starts from rest: the
    # yaw effort from the resume (tick 240) on is within 0.05 N·m of the same stream
    # without a stall. Repeating the measured joints as a 1 kHz setpoint during the hold
    # made the first fresh command a velocity step, (setpoint − measured) per ms: up to
    # 3.5 N·m off here, the motor at ftmax.
    ftmax = float(SimRunner(static_scenario).world.psm.ftmax[0])
    held = _yaw_ramp_with_stall(static_scenario, stall=True)
    smooth = _yaw_ramp_with_stall(static_scenario, stall=False)
    assert np.abs(held[240:300] - smooth[240:300]).max() < 0.05
    assert np.abs(held[200:300]).max() < 0.2 * ftmax  # through the hold and the resume
