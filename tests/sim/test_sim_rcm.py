"""The world places the PSM's remote centre of motion at the trocar: whatever the joints, the
tool shaft passes through the trocar point (world frame).

Hypothesis (derandomized) draws joint vectors within the limits; three base mountings.
Tolerances: shaft line to trocar 1e-9 m; trocar site = PSM base origin (DH frame 0) 1e-12 m.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.models import dh_frame_name
from hal.mujoco import Scenario, SimWorld
from hal.mujoco.world_mjcf import TROCAR_SITE, arm_prefix

BASES = {
    "default": None,
    "yawed_and_rolled": {"position_m": (0.05, -0.03, 0.22), "rpy_rad": (0.5, -0.2, 1.1)},
    "steep": {"position_m": (-0.1, 0.1, 0.25), "rpy_rad": (-0.9, 0.4, -2.5)},
}
_worlds: dict[str, SimWorld] = {}


def _world(scenario: Scenario, name: str) -> SimWorld:
    if name not in _worlds:
        base = BASES[name]
        s = scenario
        if base is not None:
            psm = scenario.psm.model_copy(update={"base": scenario.psm.base.model_validate(base)})
            s = scenario.model_copy(update={"psm": psm})
        _worlds[name] = SimWorld(s)
    return _worlds[name]


def _site(world: SimWorld, name: str) -> tuple[np.ndarray, np.ndarray]:
    sid = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_SITE, name)
    assert sid >= 0, name
    return world.data.site_xpos[sid].copy(), world.data.site_xmat[sid].reshape(3, 3).copy()


def _distance_to_line(p: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> float:
    d = p - origin
    return float(np.linalg.norm(d - (d @ direction) * direction))


psm_q = st.tuples(
    st.floats(-1.588, 1.588),
    st.floats(-0.925025, 0.925025),
    st.floats(0.0, 0.24),
    st.floats(-4.53786, 4.53786),
    st.floats(-1.39626, 1.39626),
    st.floats(-1.39626, 1.39626),
)


@pytest.mark.parametrize("base", sorted(BASES))
@settings(max_examples=150, deadline=None, derandomize=True)
@given(q=psm_q)
def test_shaft_passes_through_the_trocar(
    default_scenario: Scenario, base: str, q: tuple[float, ...]
) -> None:
    world = _world(default_scenario, base)
    world.psm.qpos[:] = q
    mujoco.mj_kinematics(world.model, world.data)
    prefix = arm_prefix(world.psm.name)
    trocar, _ = _site(world, TROCAR_SITE)
    rcm, _ = _site(world, prefix + dh_frame_name(0))
    assert np.linalg.norm(trocar - rcm) < 1e-12
    # Modified DH: the insertion slides along z3 and the shaft rolls about z4.
    for frame in (3, 4):
        origin, R = _site(world, prefix + dh_frame_name(frame))
        assert _distance_to_line(trocar, origin, R[:, 2]) < 1e-9


def test_trocar_is_the_scenario_psm_base(default_scenario: Scenario) -> None:
    world = _world(default_scenario, "default")
    trocar, _ = _site(world, TROCAR_SITE)
    np.testing.assert_array_equal(trocar, default_scenario.psm.base.position_m)
    surface_z = default_scenario.phantom.pose.position_m[2]
    assert trocar[2] > surface_z + 0.05  # the trocar is above the phantom
