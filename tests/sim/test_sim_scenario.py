"""Scenario files: the built-in ones load and round-trip; a malformed file is refused with a
`ScenarioError` naming the field; built-in plans stay inside the MTM's reach.

Tolerances: plan waypoints reachable by the MTM's first three joints within their limits,
residual < 1e-6 m; the first waypoint is the initial handle position within 1 mm.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares

from hal.models import fk_tool, load_arm
from hal.mujoco import Scenario, ScenarioError, load_scenario, save_scenario
from hal.mujoco.scenario import SCENARIO_DIR

BUILTIN = ["default", "geometry_adaptation", "pose_adaptation"]


def test_builtin_scenarios_are_all_listed() -> None:
    assert sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")) == BUILTIN


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_save_load_round_trip(tmp_path: Path, name: str, suffix: str) -> None:
    scenario = load_scenario(name)
    path = tmp_path / f"copy{suffix}"
    save_scenario(scenario, path)
    assert load_scenario(path) == scenario


def _data(default_scenario: Scenario) -> dict[str, Any]:
    return default_scenario.model_dump(mode="json")


def _set(data: dict[str, Any], path: str, value: Any) -> None:
    *parents, last = path.split(".")
    node: Any = data
    for key in parents:
        node = node[int(key)] if key.isdigit() else node[key]
    if value is _DELETE:
        del node[last]
    elif last.isdigit():
        node[int(last)] = value
    else:
        node[last] = value


_DELETE = object()

MALFORMED = [
    ("phantom.stiffness_n_per_m", -3.0, "phantom.stiffness_n_per_m"),
    ("phantom.stifness_n_per_m", 300.0, "phantom.stifness_n_per_m"),  # typo: extra key
    ("psm.q0", [0.0, 0.35, 0.08, 0.0, 0.0], "psm.q0"),
    ("mtm.q0.1", 2.0, "mtm.q0[1]"),
    ("sensor.noise_sigma_n", "0.1", "sensor.noise_sigma_n"),
    ("sensor.bias_n", [0.0, 0.0], "sensor.bias_n"),
    ("sensor.bandwidth_hz", 800.0, "sensor.bandwidth_hz"),
    ("surgeon.plan.2.t_s", 0.5, "plan[2].t_s"),
    ("surgeon.plan.1.coag", "hold", "surgeon.plan[1].coag"),
    ("surgeon.stiffness_n_per_m", float("nan"), "surgeon.stiffness_n_per_m"),
    ("surgeon.tremor.frequency_min_hz", 13.0, "frequency_min_hz"),
    ("phantom_motion.0.kind", "spin", "phantom_motion[0]"),
    ("phantom.contact_timeconst_s", 0.001, "phantom.contact_timeconst_s"),
    ("psm.pid.kd", [1.0, 2.0], "psm.pid.kd"),
    ("psm.name", "MTMR", "psm.name"),
    ("seed", -1, "seed"),
    ("dt_s", True, "dt_s"),
    ("surgeon", _DELETE, "surgeon"),
]


@pytest.mark.parametrize(("path", "value", "named"), MALFORMED)
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_malformed_file_names_the_field(
    tmp_path: Path, default_scenario: Scenario, path: str, value: Any, named: str, suffix: str
) -> None:
    data = _data(default_scenario)
    _set(data, path, value)
    file = tmp_path / f"bad{suffix}"
    file.write_text(json.dumps(data) if suffix == ".json" else yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"invalid scenario") as info:
        load_scenario(file)
    assert named in str(info.value)
    assert str(file) in str(info.value)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("- just\n- a list\n", "top level must be a mapping"), ("a: [1, 2\n", "cannot read")],
)
def test_unreadable_files(tmp_path: Path, text: str, expected: str) -> None:
    file = tmp_path / "bad.yaml"
    file.write_text(text)
    with pytest.raises(ScenarioError, match=expected):
        load_scenario(file)


def test_unknown_scenario_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError, match="pose_adaptation"):
        load_scenario("no_such_scenario")


@pytest.mark.parametrize("name", BUILTIN)
def test_plans_are_within_the_mtm_reach(name: str) -> None:
    scenario = load_scenario(name)
    mtm = load_arm("mtm")
    q0 = np.array(scenario.mtm.q0)
    start = fk_tool(mtm, q0)[:3, 3]
    assert np.linalg.norm(np.array(scenario.surgeon.plan[0].position_m) - start) < 1e-3
    lo, hi = mtm.qmin[:3], mtm.qmax[:3]
    guess = q0[:3]
    for waypoint in scenario.surgeon.plan:
        target = np.array(waypoint.position_m)

        def residual(q3: np.ndarray, target: np.ndarray = target) -> np.ndarray:
            return fk_tool(mtm, np.concatenate([q3, q0[3:]]))[:3, 3] - target

        fit = least_squares(residual, guess, bounds=(lo, hi))
        assert np.linalg.norm(fit.fun) < 1e-6, (waypoint.t_s, target)
        guess = fit.x
