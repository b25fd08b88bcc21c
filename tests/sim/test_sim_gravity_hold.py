"""In the full world, the MuJoCo MTM under pinocchio gravity compensation (servo_jf every
tick through the device) holds still; without it, it falls.

No hand on the handle (grasp off). Tolerances: handle drift < 0.1 mm over 2 s, with the
world's joint friction and with friction and damping removed (the stricter case); the
uncompensated control falls > 1 cm within 0.5 s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hal.mujoco import GravityCompensation, Scenario, SimRunner

CONFIGS = {
    "q0": None,
    "reach": (0.4, 0.8, -0.6, 1.0, 0.5, 0.3, 1.0),
    "folded": (-0.8, 0.1, 0.4, -1.0, 2.0, -0.5, -3.0),
}


def _runner(scenario: Scenario, make_variant: Any, config: str, frictionless: bool) -> SimRunner:
    updates: dict[str, Any] = {"surgeon": {"grasp_at_start": False}}
    if CONFIGS[config] is not None:
        updates["mtm"] = {"q0": CONFIGS[config]}
    runner = SimRunner(make_variant(scenario, **updates))
    if frictionless:
        dofs = runner.world.mtm.dof_slice
        runner.world.model.dof_frictionloss[dofs] = 0.0
        runner.world.model.dof_damping[dofs] = 0.0
    runner.connect()
    return runner


def _drift(runner: SimRunner, ticks: int, compensate: bool) -> float:
    gravity = GravityCompensation(runner.world, runner.mtm.name)
    start = runner.world.mtm.tool_position_in_base().copy()
    zero = np.zeros(runner.world.mtm.n)

    def controller(r: SimRunner) -> None:
        q = r.mtm.measured_js().position
        r.mtm.servo_jf(gravity.torque(q) if compensate else zero)

    runner.run_lockstep(ticks, controller)
    assert runner.mtm.rejected == 0
    return float(np.linalg.norm(runner.world.mtm.tool_position_in_base() - start))


@pytest.mark.parametrize("frictionless", [False, True])
@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_gravity_compensated_mtm_holds_still(
    static_scenario: Scenario, make_variant: Any, config: str, frictionless: bool
) -> None:
    runner = _runner(static_scenario, make_variant, config, frictionless)
    assert _drift(runner, 2000, compensate=True) < 1e-4


def test_uncompensated_mtm_falls(static_scenario: Scenario, make_variant: Any) -> None:
    runner = _runner(static_scenario, make_variant, "q0", frictionless=False)
    assert _drift(runner, 500, compensate=False) > 1e-2
