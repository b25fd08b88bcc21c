"""The scripted surgeon: the handle follows the plan under gravity compensation only; tremor
is in its band; wander is lateral; the hand force is bounded; plan events reach the pedals.

Seeds: the scenario seed (1) and numpy default_rng(SEED). Tolerances (default plan, 11.5 s,
MTM gravity-compensated, no other control): without tremor and wander the handle is within
2 mm of the target at all times, 1 mm RMS, 0.5 mm at the end (rest); with them, within
6 mm (wander 2 mm and tremor 0.1 mm per axis on top). Unit checks on the surgeon alone:
tremor force peak in [8, 12] Hz; wander ⟂ the segment to 1e-12 N; |f| ≤ max_force_n.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hal.interfaces import PedalState
from hal.mujoco import GravityCompensation, Scenario, ScriptedSurgeon, SimRunner
from hal.mujoco.plan import SurgeonSetup, Waypoint

SEED = 20240611


def _follow(scenario: Scenario) -> np.ndarray:
    """Handle-to-target distance [m] at every tick of the plan (gravity compensation only)."""
    ticks = 11500
    runner = SimRunner(scenario, record_ticks=ticks)
    gravity = GravityCompensation(runner.world, runner.mtm.name)
    runner.connect()
    runner.run_lockstep(ticks, lambda r: r.mtm.servo_jf(gravity.torque(r.world.mtm.qpos)))
    log = runner.truth_log
    assert log is not None
    return np.linalg.norm(log["mtm_tool_position_m"] - log["handle_target_m"], axis=1)


def test_handle_follows_the_plan(static_scenario: Scenario, make_variant: Any) -> None:
    quiet = make_variant(
        static_scenario,
        surgeon={"tremor": {"amplitude_m": 0.0}, "wander": {"amplitude_m": 0.0}},
    )
    error = _follow(quiet)
    assert error.max() < 2e-3
    assert np.sqrt(np.mean(error**2)) < 1e-3
    assert error[-1] < 5e-4


def test_handle_follows_the_plan_with_tremor_and_wander(static_scenario: Scenario) -> None:
    error = _follow(static_scenario)
    assert error.max() < 6e-3
    assert np.sqrt(np.mean(error**2)) > 5e-4  # the wander is really there


def _surgeon(**updates: Any) -> ScriptedSurgeon:
    plan = (
        Waypoint(t_s=0.0, position_m=(0.0, -0.44, -0.08)),
        Waypoint(t_s=1.0, position_m=(0.05, -0.44, -0.08)),
        Waypoint(t_s=3.0, position_m=(0.05, -0.40, -0.12)),
    )
    setup = SurgeonSetup(plan=plan).model_copy(update=updates)
    return ScriptedSurgeon(setup, 0.001, np.random.default_rng(SEED))


def _force_with_handle_on_target(surgeon: ScriptedSurgeon, ticks: int) -> np.ndarray:
    """Forces when the handle sits exactly on the planned target (impedance sees only the
    tremor and wander)."""
    out = np.zeros((ticks, 3))
    for k in range(ticks):
        t = k * surgeon.dt_s
        surgeon.interpolate(t)
        out[k] = surgeon.update(t, surgeon.target_m.copy())
    return out


def test_tremor_is_in_its_band() -> None:
    base = SurgeonSetup(plan=(Waypoint(t_s=0.0, position_m=(0.0, -0.44, -0.08)),))
    surgeon = _surgeon(
        plan=base.plan,
        wander=base.wander.model_copy(update={"amplitude_m": 0.0}),
        damping_n_s_per_m=0.0,
    )
    force = _force_with_handle_on_target(surgeon, 4096)
    freqs = np.fft.rfftfreq(4096, d=0.001)
    for axis in range(3):
        spectrum = np.abs(np.fft.rfft(force[:, axis]))
        assert 8.0 <= freqs[np.argmax(spectrum)] <= 12.0
    amplitude = surgeon.k * surgeon.setup.tremor.amplitude_m
    assert np.abs(force).max() <= amplitude * (1 + 1e-9)


def test_wander_is_lateral_to_the_planned_segment() -> None:
    base = SurgeonSetup(plan=(Waypoint(t_s=0.0, position_m=(0.0, 0.0, 0.0)),))
    surgeon = _surgeon(
        tremor=base.tremor.model_copy(update={"amplitude_m": 0.0}), damping_n_s_per_m=0.0
    )  # no damping: the handle's finite-difference velocity is not the plan's exact one
    force = _force_with_handle_on_target(surgeon, 3000)
    u1 = np.array([0.05, 0.0, 0.0]) / 0.05
    u2 = np.array([0.0, 0.04, -0.04]) / np.hypot(0.04, 0.04)
    # At a waypoint's tick the next segment starts: compare strictly inside each segment.
    assert np.abs(force[:1000] @ u1).max() < 1e-12
    assert np.abs(force[1001:3000] @ u2).max() < 1e-12
    assert np.abs(force[:1000]).max() > 0.1  # 2 mm at 300 N/m: there is wander


def test_hand_force_is_bounded_and_zero_without_grasp() -> None:
    surgeon = _surgeon(max_force_n=5.0)
    far = np.array([0.3, -0.2, 0.1])
    assert np.linalg.norm(surgeon.update(0.0, far)) == pytest.approx(5.0, rel=1e-12)
    released = _surgeon(grasp_at_start=False)
    np.testing.assert_array_equal(released.update(0.0, far), np.zeros(3))


def test_plan_events_reach_the_pedals(static_scenario: Scenario, make_variant: Any) -> None:
    x = static_scenario.surgeon.plan[0].position_m
    plan = [
        {"t_s": 0.0, "position_m": x},
        {"t_s": 0.1, "position_m": x, "coag": "tap"},
        {"t_s": 0.3, "position_m": x, "clutch": "pressed"},
        {"t_s": 0.4, "position_m": x, "clutch": "released", "operator_present": False},
        {"t_s": 0.5, "position_m": x, "grasp": False, "coag": "pressed"},
    ]
    runner = SimRunner(make_variant(static_scenario, surgeon={"plan": plan}))
    runner.connect()
    seen: dict[int, tuple[Any, ...]] = {}

    def watch(r: SimRunner) -> None:
        p = r.pedals
        seen[r.world.tick] = (
            p.coag(),
            p.clutch(),
            p.operator_present(),
            r.world.hand_force_n.copy(),
        )

    runner.run_lockstep(600, watch)
    released, pressed, tap = PedalState.RELEASED, PedalState.PRESSED, PedalState.TAP
    assert seen[99][:3] == (released, released, True)
    assert seen[100][0] is tap and seen[199][0] is tap  # a tap reads TAP for 0.1 s
    assert seen[200][0] is released
    assert seen[300][1] is pressed and seen[399][1] is pressed
    assert seen[400][1:3] == (released, False)
    assert seen[499][3].any()
    assert seen[500][0] is pressed and not seen[500][3].any()  # hand off the handle


def test_wander_gain_scales_the_wander_from_its_waypoint_on() -> None:
    # No tremor, no damping, handle on target: the force is K·wander. Gain 0.25 from t = 1 s.
    plan = (
        Waypoint(t_s=0.0, position_m=(0.0, -0.44, -0.08)),
        Waypoint(t_s=1.0, position_m=(0.05, -0.44, -0.08), wander_gain=0.25),
        Waypoint(t_s=3.0, position_m=(0.10, -0.44, -0.08)),
    )
    base = SurgeonSetup(plan=plan)
    surgeon = _surgeon(
        plan=plan, tremor=base.tremor.model_copy(update={"amplitude_m": 0.0}), damping_n_s_per_m=0.0
    )
    force = np.linalg.norm(_force_with_handle_on_target(surgeon, 3000), axis=1)
    k, a = surgeon.k, surgeon.setup.wander.amplitude_m
    assert force[:1000].max() > 0.1  # full wander before
    assert force[1001:].max() <= 0.25 * k * a * np.sqrt(3) * (1 + 1e-9)  # a quarter after
