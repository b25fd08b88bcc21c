"""Scripted phantom motion moves the phantom as written, and a tool held in contact feels it.

Tolerances: phantom position = rest + Σ sines + Σ smoothed steps at every tick to 1e-12 m;
the compliant surface rides on it (surface site = phantom position + displacement along the
normal, 1e-12 m); with the tool held pressing (~1 N) on a phantom heaving ±1 mm at 0.5 Hz,
the normal force swings ±k·1 mm = ±0.3 N within 15 %.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from hal.mujoco import Scenario, SimRunner
from hal.mujoco.phantom_motion import smoothstep
from hal.mujoco.world_mjcf import SURFACE_BODY

SINE = {"kind": "sine", "amplitude_m": (0.002, 0.0, 0.003), "frequency_hz": 0.5}
STEP = {"kind": "step", "t_s": 0.5, "displacement_m": (0.01, -0.005, 0.0), "ramp_s": 0.2}


def _expected(rest: np.ndarray, t: float) -> np.ndarray:
    sine = np.array(SINE["amplitude_m"]) * math.sin(2 * math.pi * 0.5 * t)
    step = np.array(STEP["displacement_m"]) * (smoothstep((t - 0.5) / 0.2) if t >= 0.5 else 0.0)
    return rest + sine + step


def test_phantom_moves_as_scripted(static_scenario: Scenario, make_variant: Any) -> None:
    scenario = make_variant(static_scenario, phantom_motion=[SINE, STEP])
    runner = SimRunner(scenario, record_ticks=1200)
    runner.run_lockstep(1200)
    log = runner.truth_log
    assert log is not None
    rest = np.array(scenario.phantom.pose.position_m)
    expected = np.array([_expected(rest, t) for t in log["t_s"]])
    assert np.abs(log["phantom_position_m"] - expected).max() < 1e-12
    assert np.abs(log["phantom_position_m"][-1] - rest).max() > 5e-3  # it did move
    world = runner.world
    sid = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_SITE, SURFACE_BODY)
    surface = world.phantom_position_m + np.array([0, 0, world.surface_displacement_m()])
    assert np.abs(world.data.site_xpos[sid] - surface).max() < 1e-12
    np.testing.assert_array_equal(world.phantom_pose()[:3, 3], world.phantom_position_m)


def test_held_tool_feels_the_heave(static_scenario: Scenario, make_variant: Any) -> None:
    heave = {"kind": "sine", "amplitude_m": (0.0, 0.0, 0.001), "frequency_hz": 0.5, "start_s": 2.0}
    runner = SimRunner(make_variant(static_scenario, phantom_motion=[heave]))
    runner.connect()
    q = np.array(static_scenario.psm.q0)
    insertion0 = q[2]
    R = runner.world.psm.rotation_base_to_world
    normal = []
    for k in range(6000):
        q[2] = insertion0 + (0.018 + 1.0 / 300.0) * min(1.0, k / 1000)
        runner.psm.servo_jp(q)
        runner.tick()
        if k >= 2000:
            normal.append((R @ runner.world.contact_force_n)[2])
    swing = 0.5 * (max(normal) - min(normal))
    k_surface = static_scenario.phantom.stiffness_n_per_m
    assert abs(swing - k_surface * 0.001) < 0.15 * k_surface * 0.001
    assert min(normal) > 0.3  # contact kept throughout
