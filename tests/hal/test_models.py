"""Robot descriptions: YAML = SPEC §7, DH forward kinematics, pinocchio model, PSM RCM.

Seeds: numpy default_rng(20240611) for random joint vectors; hypothesis derandomized.
Tolerances: pinocchio vs DH 1e-9 m / 1e-9 rad; hand-derived poses 1e-12 with exact π/2
angles, and 2e-5 m / rad with the table's rounded 1.5708 (|1.5708 − π/2| = 3.7e-6 rad per
joint); RCM to shaft-line distance 1e-9 m.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.models import (
    ArmDescription,
    DescriptionError,
    JointVectorError,
    build_model,
    fk_frames,
    fk_tool,
    load_arm,
    parse_arm,
)
from hal.models.pinocchio_model import frame_ids

SEED = 20240611
N_RANDOM = 200
MODELS_DIR = Path(__file__).resolve().parents[2] / "hal" / "models"

# SPEC §7, copied verbatim: (name, type, alpha, a, d, offset, qmin, qmax, ftmax).
SPEC_MTM = [
    ("outer_yaw", "revolute", 1.5708, 0, 0, -1.5708, -1.13446, 0.698132, 1.86083),
    ("shoulder_pitch", "revolute", 0, 0.2794, 0, -1.5708, -0.31416, 1.13446, 3.21662),
    ("elbow_pitch", "revolute", -1.5708, 0.3645, 0, 1.5708, -0.872665, 0.610865, 1.95978),
    ("wrist_platform", "revolute", 1.5708, 0, 0.1506, 0, -1.6580, 3.5779, 0.30901),
    ("wrist_pitch", "revolute", -1.5708, 0, 0, 0, -1.6580, 3.2288, 0.09684),
    ("wrist_yaw", "revolute", 1.5708, 0, 0, -1.5708, -0.785398, 0.785398, 0.09684),
    ("wrist_roll", "revolute", 0, 0, 0, 1.5708, -8.37758, 7.85398, 0.02288),
]
SPEC_PSM = [
    ("yaw", "revolute", 1.5708, 0, 0, 1.5708, -1.588, 1.588, 3.316101),
    ("pitch", "revolute", -1.5708, 0, 0, -1.5708, -0.925025, 0.925025, 3.316101),
    ("insertion", "prismatic", 1.5708, 0, 0, -0.4318, 0, 0.24, 9.877926),
    ("roll", "revolute", 0, 0, 0.4162, 0, -4.53786, 4.53786, 0.33),
    ("wrist_pitch", "revolute", -1.5708, 0, 0, -1.5708, -1.39626, 1.39626, 0.25),
    ("wrist_yaw", "revolute", -1.5708, 0.0091, 0, -1.5708, -1.39626, 1.39626, 0.20),
]
SPEC_TOOL_ROTATION_PSM = ((0, -1, 0), (0, 0, 1), (-1, 0, 0))


@cache
def arm(name: str) -> ArmDescription:
    return load_arm(name)


@cache
def model(name: str) -> pin.Model:
    return build_model(arm(name))


def raw(name: str) -> dict[str, Any]:
    return yaml.safe_load((MODELS_DIR / f"{name}.yaml").read_text())


def exact_right_angles(name: str) -> ArmDescription:
    """The arm with every ±1.5708 of the table replaced by ±π/2 (for hand-derived poses)."""
    data = raw(name)
    for j in data["joints"]:
        for key in ("alpha", "offset"):
            if abs(abs(j[key]) - 1.5708) < 1e-12:
                j[key] = math.copysign(math.pi / 2, j[key])
    return parse_arm(data)


def random_qs(desc: ArmDescription, n: int, seed: int = SEED) -> np.ndarray:
    return np.random.default_rng(seed).uniform(desc.qmin, desc.qmax, size=(n, desc.n_joints))


def pin_frames(name: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n+1, 4, 4) DH frames and (4, 4) tool frame from pinocchio."""
    m = model(name)
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    dh_ids, tool_id = frame_ids(m, arm(name).n_joints)
    return np.array([data.oMf[i].homogeneous for i in dh_ids]), data.oMf[tool_id].homogeneous


def pose_errors(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(position error [m], rotation angle error [rad]) between (..., 4, 4) poses."""
    A, B = A.reshape(-1, 4, 4), B.reshape(-1, 4, 4)
    dp = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1).max()
    dr = max(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])) for a, b in zip(A, B, strict=True))
    return float(dp), float(dr)


# --- the data files are the SPEC tables ------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "table", "convention"),
    [
        ("mtm", SPEC_MTM, "standard"),
        ("psm", SPEC_PSM, "modified"),
    ],
)
def test_yaml_is_spec_table_verbatim(name: str, table: list[tuple], convention: str) -> None:
    desc = arm(name)
    assert desc.convention == convention
    rows = [
        (j.name, j.type, j.alpha, j.a, j.d, j.offset, j.qmin, j.qmax, j.ftmax) for j in desc.joints
    ]
    assert rows == [tuple(float(x) if not isinstance(x, str) else x for x in r) for r in table]


def test_psm_tool_offset_and_jaw_are_spec() -> None:
    desc = arm("psm")
    assert desc.tool_rotation == tuple(tuple(float(x) for x in r) for r in SPEC_TOOL_ROTATION_PSM)
    assert desc.tool_translation == (0.0, 0.0, 0.0)
    assert desc.jaw is not None
    assert (desc.jaw.qmin, desc.jaw.qmax) == (-0.698132, 1.39626)
    assert np.array_equal(arm("mtm").transform_tool_to_last, np.eye(4))


# --- hand-derived poses (independent of the code under test) ---------------------------------

# MTM, q = 0 (θ = offsets), exact right angles. Standard DH, frame by frame:
#   frame 1: Rz(−90°)Rx(90°): x1 = −y0, y1 = z0, z1 = −x0 (shoulder pitch axis), origin 0.
#   frame 2: Rz(−90°), a2 along x2 = −z0: elbow at (0, 0, −0.2794) (upper arm hangs down).
#   frame 3: Rz(90°)Tx(a3)Rx(−90°): x3 = −y0, y3 = x0, z3 = z0: forearm end at
#            (0, −0.3645, −0.2794), horizontal; wrist platform axis z3 vertical.
#   frame 4: Tz(0.1506) Rx(90°): origin (0, −0.3645, −0.1288); x4 = −y0, y4 = z0, z4 = −x0.
#   frame 5: Rx(−90°): x5 = −y0, y5 = x0, z5 = z0.
#   frame 6: Rz(−90°)Rx(90°): x6 = −x0, y6 = z0, z6 = y0.
#   frame 7: Rz(90°): x7 = z0, y7 = x0, z7 = y0.
MTM_Q0_ORIGINS = [
    (0, 0, 0),
    (0, 0, 0),
    (0, 0, -0.2794),
    (0, -0.3645, -0.2794),
    (0, -0.3645, -0.1288),
    (0, -0.3645, -0.1288),
    (0, -0.3645, -0.1288),
    (0, -0.3645, -0.1288),
]
MTM_Q0_TOOL_R = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=float)  # columns x7 y7 z7
# PSM, q = 0, exact right angles. Modified DH:
#   frames 1, 2 at the RCM; frame 3: x3 = −y0, y3 = −x0, z3 = −z0 (shaft points down),
#   origin d3 = −0.4318 along z3 → (0, 0, 0.4318); frame 4: 0.4162 further → (0, 0, 0.0156);
#   frame 5: x5 = −z0, y5 = −y0, z5 = −x0; frame 6: 0.0091 along x5 → (0, 0, 0.0065),
#   x6 = −x0, y6 = −z0, z6 = −y0. Tool = R6 · [[0,−1,0],[0,0,1],[−1,0,0]]:
#   x_tool = −z6 = y0, y_tool = −x6 = x0, z_tool = y6 = −z0 (along the shaft, into the patient).
PSM_Q0_ORIGINS = [(0, 0, 0)] * 3 + [(0, 0, 0.4318), (0, 0, 0.0156), (0, 0, 0.0156), (0, 0, 0.0065)]
PSM_Q0_TOOL_R = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)


@pytest.mark.parametrize(
    ("name", "origins", "tool_R"),
    [
        ("mtm", MTM_Q0_ORIGINS, MTM_Q0_TOOL_R),
        ("psm", PSM_Q0_ORIGINS, PSM_Q0_TOOL_R),
    ],
)
def test_hand_derived_pose_at_zero(name: str, origins: list, tool_R: np.ndarray) -> None:
    exact = exact_right_angles(name)
    q0 = np.zeros(exact.n_joints)
    F = fk_frames(exact, q0)
    np.testing.assert_allclose(F[:, :3, 3], np.array(origins, dtype=float), rtol=0, atol=1e-12)
    np.testing.assert_allclose(fk_tool(exact, q0)[:3, :3], tool_R, rtol=0, atol=1e-12)
    m = build_model(exact)
    data = m.createData()
    pin.framesForwardKinematics(m, data, q0)
    tool = data.oMf[m.getFrameId("tool")]
    np.testing.assert_allclose(tool.translation, origins[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tool.rotation, tool_R, rtol=0, atol=1e-12)
    # The verbatim table (1.5708 instead of π/2) is within the rounding of those angles.
    _, tool_pin = pin_frames(name, np.zeros(exact.n_joints))
    assert np.abs(tool_pin[:3, 3] - origins[-1]).max() < 2e-5
    assert np.linalg.norm(pin.log3(tool_pin[:3, :3].T @ tool_R)) < 2e-5


def test_psm_insertion_moves_tool_along_shaft() -> None:
    # Hand check: the tip sits 6.5 mm above the RCM at q = 0 and insertion moves it down −z0.
    exact = exact_right_angles("psm")
    q = np.array([0, 0, 0.1, 0, 0, 0])
    np.testing.assert_allclose(fk_tool(exact, q)[:3, 3], (0, 0, 0.0065 - 0.1), rtol=0, atol=1e-12)


# --- pinocchio = DH -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_pinocchio_fk_equals_dh_fk(name: str) -> None:
    desc = arm(name)
    worst_p = worst_r = 0.0
    for q in random_qs(desc, N_RANDOM):
        frames_pin, tool_pin = pin_frames(name, q)
        dp, dr = pose_errors(frames_pin, fk_frames(desc, q))
        tp, tr = pose_errors(tool_pin, fk_tool(desc, q))
        worst_p, worst_r = max(worst_p, dp, tp), max(worst_r, dr, tr)
    assert worst_p < 1e-9
    assert worst_r < 1e-9


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_pinocchio_model_carries_limits_and_joint_dynamics(name: str) -> None:
    desc, m = arm(name), model(name)
    assert m.nq == m.nv == desc.n_joints
    assert [m.names[i] for i in range(1, m.njoints)] == list(desc.joint_names)
    np.testing.assert_array_equal(m.lowerPositionLimit, desc.qmin)
    np.testing.assert_array_equal(m.upperPositionLimit, desc.qmax)
    np.testing.assert_array_equal(m.upperEffortLimit, desc.ftmax)
    np.testing.assert_array_equal(
        m.upperDryFrictionLimit, [j.coulomb_friction for j in desc.joints]
    )
    np.testing.assert_array_equal(m.damping, [j.damping for j in desc.joints])
    np.testing.assert_array_equal(m.armature, [j.armature for j in desc.joints])
    assert sum(i.mass for i in m.inertias) == pytest.approx(sum(j.link.mass for j in desc.joints))
    assert m.check(m.createData())


def test_gravity_within_effort_limits_everywhere() -> None:
    # The plausible masses must leave the motors headroom for gravity compensation.
    for name in ("mtm", "psm"):
        desc, m = arm(name), model(name)
        data = m.createData()
        g = np.array([pin.computeGeneralizedGravity(m, data, q) for q in random_qs(desc, 2000)])
        assert np.all(np.abs(g).max(axis=0) < 0.9 * desc.ftmax), name


def test_wrong_joint_vector_is_a_typed_error() -> None:
    with pytest.raises(JointVectorError, match=r"shape \(7,\)"):
        fk_frames(arm("mtm"), np.zeros(6))
    with pytest.raises(JointVectorError, match="finite"):
        fk_frames(arm("psm"), np.array([0, 0, np.nan, 0, 0, 0]))


# --- PSM remote centre of motion ------------------------------------------------------------

_psm = arm("psm")
_psm_q = st.tuples(*[st.floats(j.qmin, j.qmax) for j in _psm.joints]).map(np.array)


def _rcm_to_shaft_distance(frames: np.ndarray) -> tuple[float, float]:
    """(distance of the base origin to the shaft line, distance of frame 3 to it) [m].

    The shaft line passes through DH frame 4 (the wrist) along z4 (the roll axis)."""
    p4, u = frames[4, :3, 3], frames[4, :3, 2]

    def to_line(p: np.ndarray) -> float:
        return float(np.linalg.norm(np.cross(p - p4, u)))

    return to_line(np.zeros(3)), to_line(frames[3, :3, 3])


@settings(max_examples=300, derandomize=True, deadline=None)
@given(q=_psm_q)
def test_psm_shaft_passes_through_rcm(q: np.ndarray) -> None:
    for frames in (fk_frames(_psm, q), pin_frames("psm", q)[0]):
        d_rcm, d_frame3 = _rcm_to_shaft_distance(frames)
        assert d_rcm < 1e-9
        assert d_frame3 < 1e-9


# --- malformed descriptions -----------------------------------------------------------------


DELETE = object()
MALFORMED = [  # (what, dotted path in psm.yaml, new value or DELETE, expected message regex)
    (
        "wrong type",
        "joints.1.alpha",
        "ninety",
        r"joints\[1\]\.alpha: Input should be a valid number",
    ),
    ("bool as number", "joints.4.damping", True, r"joints\[4\]\.damping: Input should be a valid"),
    ("missing field", "joints.0.ftmax", DELETE, r"joints\[0\]\.ftmax: Field required"),
    ("qmin > qmax", "joints.2.qmin", 0.5, r"joints\[2\]: .*qmin \(0\.5\) must be < qmax \(0\.24\)"),
    ("convention", "convention", "craig", r"convention: Input should be 'standard' or 'modified'"),
    ("joint type", "joints.0.type", "ball", r"joints\[0\]\.type: .*'revolute' or 'prismatic'"),
    ("negative mass", "joints.3.link.mass", -0.1, r"joints\[3\]\.link\.mass: .*greater than 0"),
    ("ftmax zero", "joints.3.ftmax", 0.0, r"joints\[3\]\.ftmax: Input should be greater than 0"),
    (
        "negative friction",
        "joints.1.coulomb_friction",
        -1.0,
        r"joints\[1\]\.coulomb_friction: .*greater than or equal to 0",
    ),
    (
        "inertia triangle",
        "joints.0.link.inertia",
        [1, 1, 3, 0, 0, 0],
        r"joints\[0\]\.link: .*triangle",
    ),
    (
        "inertia not PD",
        "joints.0.link.inertia",
        [1, 1, 1, 2, 0, 0],
        r"joints\[0\]\.link: .*definite",
    ),
    ("com length", "joints.0.link.com", [0, 0], r"joints\[0\]\.link\.com"),
    ("typo", "joints.4.ofset", 0.0, r"joints\[4\]\.ofset: Extra inputs are not permitted"),
    (
        "duplicate name",
        "joints.5.name",
        "yaw",
        r"joint names must be unique; duplicated: \['yaw'\]",
    ),
    ("tool reflection", "tool_rotation", [[1, 0, 0], [0, 1, 0], [0, 0, -1]], r"tool_rotation must"),
    ("jaw limits", "jaw.qmin", 2.0, r"jaw: .*qmin \(2\.0\) must be < qmax"),
    ("no joints", "joints", [], r"joints: .*at least 1 item"),
]


def _mutated_file(tmp_path: Path, dotted: str, value: object) -> Path:
    data = raw("psm")
    *parents, leaf = dotted.split(".")
    node: Any = data
    for key in parents:
        node = node[int(key)] if key.isdigit() else node[key]
    if value is DELETE:
        del node[leaf]
    else:
        node[leaf] = value
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("dotted", "value", "expected"), [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED]
)
def test_malformed_yaml_names_the_field(
    tmp_path: Path, dotted: str, value: object, expected: str
) -> None:
    path = _mutated_file(tmp_path, dotted, value)
    with pytest.raises(DescriptionError, match=expected):
        load_arm(path)


def test_unreadable_descriptions(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError, match=r"\['mtm', 'psm'\]"):
        load_arm("mtmx")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(DescriptionError, match="cannot read"):
        load_arm(bad)
    bad.write_text("- a\n- b\n")
    with pytest.raises(DescriptionError, match="top level must be a mapping"):
        load_arm(bad)


def test_exponent_without_mantissa_dot_is_a_number(tmp_path: Path) -> None:
    # PyYAML's YAML 1.1 would read 1e-5 as a string; identified parameters often look like it.
    path = tmp_path / "mtm.yaml"
    path.write_text(
        (MODELS_DIR / "mtm.yaml").read_text().replace("armature: 0.00001", "armature: 1e-5")
    )
    assert load_arm(path).joints[6].armature == 1e-5
