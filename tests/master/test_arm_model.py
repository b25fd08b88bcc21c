"""The master computes with the MTM model its config names (SPEC §7: the built-in masses
are plausible guesses, "loaded from a file so identified parameters can replace them").

Review finding: the model was hard-coded, so an identified one could not be used, and on a
real MTM the observer reads the model's error as a hand force that the free 1.5 kg mass
then renders (a released handle drifted 0.2 m in 1 s with masses 20 % off).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hal.models.description import DescriptionError, load_arm
from services.master.core import MasterConfig, MasterCore
from services.master.node import mtm_description

MODELS = Path(__file__).resolve().parents[2] / "hal" / "models"
Q = np.array([0.1, 0.3, -0.1, 0.2, 0.5, 0.0, 0.0])  # (7,) [rad]


def _mtm_file(tmp_path: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    """The built-in MTM description, edited by ``edit`` (in place), written to a file."""
    data = yaml.safe_load((MODELS / "mtm.yaml").read_text())
    edit(data)
    path = tmp_path / "mtm_edited.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _masses_times(factor: float) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        for joint in data["joints"]:
            joint["link"]["mass"] *= factor

    return edit


def test_the_configured_model_is_the_one_the_master_computes_with(tmp_path: Path) -> None:
    from pvf.keys import Keys
    from pvf.node import Node
    from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session
    from services.master.node import MasterService

    cfg = MasterConfig(arm_model=_mtm_file(tmp_path, _masses_times(1.2)))
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, Keys(namespace="test_arm_model"), session=session) as node:
            master = MasterService(node, cfg)  # the service reads its config's model
    g_file = master.core.gravity_torque(Q)
    g_builtin = MasterCore(load_arm("mtm")).gravity_torque(Q)
    # Gravity is linear in the masses (same centres of mass): 1.2× on every joint the
    # torque limits leave unclipped (tolerance 1e-9 relative).
    unclipped = np.abs(g_file) < np.asarray(master.desc.ftmax)
    assert unclipped[:3].all()
    np.testing.assert_allclose(g_file[unclipped], 1.2 * g_builtin[unclipped], rtol=1e-9)
    assert mtm_description(None).joint_names == master.desc.joint_names


def test_a_model_of_another_arm_is_refused_by_its_joints() -> None:
    with pytest.raises(DescriptionError, match="a model of the mtm needs"):
        mtm_description(MODELS / "psm.yaml")


def test_the_cli_refuses_a_wrong_model_in_one_line_before_connecting(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pvf.cli.main import app

    cfg = tmp_path / "master.yaml"
    cfg.write_text(f"arm_model: {MODELS / 'psm.yaml'}\n")
    # An endpoint nothing listens on: had the master tried to connect first, the error
    # would be about Zenoh.
    res = CliRunner().invoke(app, ["master", "--config", str(cfg), "--connect", "tcp/127.0.0.1:1"])
    assert res.exit_code == 2
    assert "error: arm_model" in res.output and "model of the mtm needs" in res.output, res.output
    missing = tmp_path / "nothing.yaml"
    cfg.write_text(f"arm_model: {missing}\n")
    res = CliRunner().invoke(app, ["master", "--config", str(cfg)])
    assert res.exit_code == 2 and "arm_model" in res.output, res.output


def _set(*path: str | int, value: object) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        node: Any = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        # Review findings: only the joint names were checked. A 2 cm longer upper arm
        # (the slave computes the MTM's pose with the built-in kinematics) put the
        # fixture 20 mm off; a tripled ftmax was taken as the joint's torque limit;
        # permuted console names let the master read a misordered sample by position.
        (_set("joints", 1, "a", value=0.2994), r"joints\[1\]\.a differs"),
        (_set("joints", 1, "ftmax", value=5.58), r"joints\[1\]\.ftmax differs"),
        (_set("joints", 1, "qmax", value=1.0), r"joints\[1\]\.qmax differs"),
        (_set("name", value="PSM1"), r": name differs"),
        (_set("console_joint_names", value=["b", "a", "c", "d", "e", "f", "g"]),
         r"console_joint_names differs"),
    ],
)  # fmt: skip
def test_anything_but_inertias_and_friction_is_the_mtms_and_is_refused_naming_the_field(
    tmp_path: Path, edit: Callable[[dict[str, Any]], None], where: str
) -> None:
    with pytest.raises(DescriptionError, match=where):
        mtm_description(_mtm_file(tmp_path, edit))


def test_numbers_written_otherwise_are_the_same_numbers(tmp_path: Path) -> None:
    # Review finding: π/2 for the file's 1.5708, or a degree round trip, was refused.
    import math

    def edit(data: dict[str, Any]) -> None:
        data["joints"][0]["alpha"] = math.pi / 2  # 1.5708 in the file: 4e-6 off
        data["joints"][2]["qmax"] = math.radians(math.degrees(data["joints"][2]["qmax"]))

    assert mtm_description(_mtm_file(tmp_path, edit)).joint_names == load_arm("mtm").joint_names
