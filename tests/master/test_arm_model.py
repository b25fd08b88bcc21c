"""The master computes with the MTM model its config names (SPEC §7: the built-in masses
are plausible guesses, "loaded from a file so identified parameters can replace them").

Review finding: the model was hard-coded, so an identified one could not be used, and on a
real MTM the observer reads the model's error as a hand force that the free 1.5 kg mass
then renders (a released handle drifted 0.2 m in 1 s with masses 20 % off).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hal.models.description import DescriptionError, load_arm
from services.master.core import MasterConfig, MasterCore
from services.master.node import mtm_description

MODELS = Path(__file__).resolve().parents[2] / "hal" / "models"
Q = np.array([0.1, 0.3, -0.1, 0.2, 0.5, 0.0, 0.0])  # (7,) [rad]


def _scaled_mtm(tmp_path: Path, factor: float) -> Path:
    data = yaml.safe_load((MODELS / "mtm.yaml").read_text())
    for joint in data["joints"]:
        joint["link"]["mass"] *= factor
    path = tmp_path / "mtm_identified.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_configured_model_is_the_one_the_core_computes_with(tmp_path: Path) -> None:
    path = _scaled_mtm(tmp_path, 1.2)
    cfg = MasterConfig(arm_model=path)
    desc = mtm_description(cfg.arm_model)
    g_file = MasterCore(desc, cfg).gravity_torque(Q)
    g_builtin = MasterCore(load_arm("mtm")).gravity_torque(Q)
    # Gravity is linear in the masses (same centres of mass): 1.2× on every joint the
    # torque limits leave unclipped (tolerance 1e-9 relative).
    unclipped = np.abs(g_file) < np.asarray(desc.ftmax)
    assert unclipped[:3].all()
    np.testing.assert_allclose(g_file[unclipped], 1.2 * g_builtin[unclipped], rtol=1e-9)
    assert mtm_description(None).joint_names == desc.joint_names


def test_a_model_of_another_arm_is_refused_by_its_joints() -> None:
    with pytest.raises(DescriptionError, match="an MTM model needs"):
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
    assert "error: arm_model" in res.output and "an MTM model needs" in res.output, res.output
    missing = tmp_path / "nothing.yaml"
    cfg.write_text(f"arm_model: {missing}\n")
    res = CliRunner().invoke(app, ["master", "--config", str(cfg)])
    assert res.exit_code == 2 and "arm_model" in res.output, res.output


@pytest.mark.parametrize(
    ("field", "value"), [("a", 0.2994), ("ftmax", 5.58), ("qmax", 1.0)]
)  # fmt: skip
def test_a_model_with_other_kinematics_or_limits_is_refused_naming_the_field(
    tmp_path: Path, field: str, value: float
) -> None:
    # Review finding: only the joint names were checked; a file with a 2 cm longer upper
    # arm (the slave computes the MTM's pose with the built-in kinematics) put the fixture
    # 20 mm off, and a tripled ftmax was taken as the joint's torque limit.
    data = yaml.safe_load((MODELS / "mtm.yaml").read_text())
    data["joints"][1][field] = value
    path = tmp_path / "mtm_other.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DescriptionError, match=rf"joints\[1\]\.{field} differs"):
        mtm_description(path)


def test_console_names_the_jaw_and_the_name_are_the_mtms_too(tmp_path: Path) -> None:
    # Review finding: permuted console names were accepted (the master's decoder then read
    # a misordered sample by position), and so were another jaw and name.
    data = yaml.safe_load((MODELS / "mtm.yaml").read_text())
    data["name"] = "PSM1"
    path = tmp_path / "mtm_named.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(DescriptionError, match=r"name differs"):
        mtm_description(path)


def test_numbers_written_otherwise_are_the_same_numbers(tmp_path: Path) -> None:
    # Review finding: π/2 for the file's 1.5708, or a degree round trip, was refused.
    import math

    data = yaml.safe_load((MODELS / "mtm.yaml").read_text())
    data["joints"][0]["alpha"] = math.pi / 2  # 1.5708 in the file: 4e-6 off
    data["joints"][2]["qmax"] = math.radians(math.degrees(data["joints"][2]["qmax"]))
    path = tmp_path / "mtm_pi.yaml"
    path.write_text(yaml.safe_dump(data))
    assert mtm_description(path).joint_names == load_arm("mtm").joint_names
