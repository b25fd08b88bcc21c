"""The generated MJCF agrees with pinocchio: kinematics, inverse dynamics, gravity.

Seeds: numpy default_rng(SEED + k). Tolerances: site poses 1e-9 m / 1e-9 rad; inverse
dynamics max |Δτ| ≤ 1e-8 · ‖τ‖∞ per sample (relative); mass matrix 1e-10 relative;
gravity-compensated hold: tool drift < 0.1 mm over 2 s at 1 ms steps.
"""

from __future__ import annotations

from functools import cache

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hal.models import (
    ArmDescription,
    arm_mjcf,
    build_model,
    dh_frame_name,
    load_arm,
    standalone_mjcf,
)
from hal.models.pinocchio_model import frame_ids

SEED = 20240611
N_RANDOM = 200
GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s²] in the world


@cache
def arm(name: str) -> ArmDescription:
    return load_arm(name)


@cache
def pin_model(name: str) -> pin.Model:
    return build_model(arm(name))


def mj_model(name: str, **kwargs: object) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(standalone_mjcf(arm(name), **kwargs))  # type: ignore[arg-type]


def random_qs(desc: ArmDescription, n: int, seed: int) -> np.ndarray:
    # 2 % inside the limits so no MuJoCo limit constraint can become active.
    margin = 0.02 * (desc.qmax - desc.qmin)
    rng = np.random.default_rng(seed)
    return rng.uniform(desc.qmin + margin, desc.qmax - margin, size=(n, desc.n_joints))


def site_poses(m: mujoco.MjModel, d: mujoco.MjData, names: list[str]) -> np.ndarray:
    out = np.tile(np.eye(4), (len(names), 1, 1))
    for k, name in enumerate(names):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        assert sid >= 0, name
        out[k, :3, :3] = d.site_xmat[sid].reshape(3, 3)
        out[k, :3, 3] = d.site_xpos[sid]
    return out


def pin_poses(name: str, q: np.ndarray) -> np.ndarray:
    """(n+2, 4, 4): DH frames 0..n then the tool frame, from pinocchio."""
    m = pin_model(name)
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    dh_ids, tool_id = frame_ids(m, arm(name).n_joints)
    return np.array([data.oMf[i].homogeneous for i in [*dh_ids, tool_id]])


def frame_names(desc: ArmDescription, prefix: str = "") -> list[str]:
    return [prefix + dh_frame_name(i) for i in range(desc.n_joints + 1)] + [prefix + "tool"]


def max_pose_error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    dp = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1).max()
    dr = max(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])) for a, b in zip(A, B, strict=True))
    return float(dp), float(dr)


def base_pose() -> np.ndarray:
    """A non-trivial mounting: rotated 30° about an oblique axis, shifted by (0.1, -0.2, 0.8) m."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.deg2rad(30.0) * np.array([1.0, 2.0, 2.0]) / 3.0)
    T[:3, 3] = (0.1, -0.2, 0.8)
    return T


# --- kinematics -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_mujoco_site_poses_equal_pinocchio(name: str) -> None:
    desc, m = arm(name), mj_model(name)
    d = mujoco.MjData(m)
    worst_p = worst_r = 0.0
    for q in random_qs(desc, N_RANDOM, SEED):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        dp, dr = max_pose_error(site_poses(m, d, frame_names(desc)), pin_poses(name, q))
        worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
    assert worst_p < 1e-9
    assert worst_r < 1e-9


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_prefixed_arm_at_a_base_pose(name: str) -> None:
    desc, T = arm(name), base_pose()
    m = mj_model(name, prefix="R_", transform_base_to_world=T)
    d = mujoco.MjData(m)
    for q in random_qs(desc, 20, SEED + 1):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        dp, dr = max_pose_error(site_poses(m, d, frame_names(desc, "R_")), T @ pin_poses(name, q))
        assert dp < 1e-9
        assert dr < 1e-9


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_mjcf_carries_limits_dynamics_and_motors(name: str) -> None:
    desc, m = arm(name), mj_model(name, prefix="A_")
    assert m.nq == m.nv == m.nu == desc.n_joints
    for k, j in enumerate(desc.joints):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "A_" + j.name)
        aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "A_" + j.name)
        assert (jid, aid) == (k, k)
        expected_type = (
            mujoco.mjtJoint.mjJNT_HINGE if j.type == "revolute" else mujoco.mjtJoint.mjJNT_SLIDE
        )
        assert m.jnt_type[jid] == expected_type
        assert tuple(m.jnt_range[jid]) == (j.qmin, j.qmax)
        assert m.jnt_limited[jid] == 1
        assert m.dof_damping[k] == j.damping
        assert m.dof_frictionloss[k] == j.coulomb_friction
        assert m.dof_armature[k] == j.armature
        assert tuple(m.actuator_ctrlrange[aid]) == (-j.ftmax, j.ftmax)
        assert m.actuator_trnid[aid, 0] == jid
        assert m.body_mass[m.jnt_bodyid[jid]] == j.link.mass
    assert m.opt.timestep == 0.001
    np.testing.assert_array_equal(m.opt.gravity, GRAVITY)


def test_fragments_compose_two_arms_in_one_world() -> None:
    # What a world builder does: both arms, prefixed, under one worldbody.
    mtm = arm_mjcf(arm("mtm"), prefix="MTMR_")
    psm = arm_mjcf(arm("psm"), prefix="PSM1_", transform_base_to_world=base_pose())
    xml = (
        '<mujoco><compiler angle="radian"/><worldbody>'
        f"{mtm.body_xml}{psm.body_xml}</worldbody><actuator>{mtm.actuator_xml}"
        f"{psm.actuator_xml}</actuator></mujoco>"
    )
    m = mujoco.MjModel.from_xml_string(xml)
    assert (m.nq, m.nu) == (13, 13)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "PSM1_tool") >= 0


# --- dynamics -------------------------------------------------------------------------------


def _inverse_dynamics_errors(name: str, rigid_only: bool, seed: int) -> float:
    desc, m = arm(name), mj_model(name)
    pm = pin_model(name).copy()
    m.opt.disableflags |= (
        mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    )  # Coulomb: a constraint in MuJoCo
    if rigid_only:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_DAMPER
        m.dof_armature[:] = 0.0
        pm.armature[:] = 0.0
    pd = pm.createData()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for q in random_qs(desc, N_RANDOM, seed):
        v = rng.normal(scale=1.0, size=desc.n_joints)  # [rad/s], [m/s]
        a = rng.normal(scale=5.0, size=desc.n_joints)  # [rad/s²], [m/s²]
        d.qpos[:], d.qvel[:], d.qacc[:] = q, v, a
        mujoco.mj_inverse(m, d)
        tau = pin.rnea(pm, pd, q, v, a)  # includes armature · a
        if not rigid_only:
            tau = tau + pm.damping * v  # MuJoCo's qfrc_inverse includes the damper's −b v
        worst = max(worst, np.abs(d.qfrc_inverse - tau).max() / np.abs(tau).max())
    return worst


@pytest.mark.parametrize("name", ["mtm", "psm"])
@pytest.mark.parametrize("rigid_only", [True, False])
def test_mujoco_inverse_dynamics_equals_rnea(name: str, rigid_only: bool) -> None:
    assert _inverse_dynamics_errors(name, rigid_only, SEED + 2) < 1e-8


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_mass_matrix_equals_crba(name: str) -> None:
    desc, m = arm(name), mj_model(name)
    d = mujoco.MjData(m)
    pm = pin_model(name)
    pd = pm.createData()
    M_mj = np.zeros((m.nv, m.nv))
    for q in random_qs(desc, 50, SEED + 3):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M_mj)
        M_pin = pin.crba(pm, pd, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        assert np.abs(M_mj - M_pin).max() < 1e-10 * np.abs(M_pin).max()


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_gravity_of_a_mounted_arm(name: str) -> None:
    # A rotated base needs gravity expressed in the base frame on the pinocchio side.
    desc, T = arm(name), base_pose()
    m = mj_model(name, transform_base_to_world=T)
    d = mujoco.MjData(m)
    pm = build_model(desc, gravity_in_base=tuple(T[:3, :3].T @ GRAVITY))
    pd = pm.createData()
    for q in random_qs(desc, 20, SEED + 4):
        d.qpos[:] = q
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(m, d)
        g = pin.computeGeneralizedGravity(pm, pd, q)
        assert np.abs(d.qfrc_inverse - g).max() < 1e-8 * np.abs(g).max()


# --- gravity compensation holds the arm -----------------------------------------------------

HOLD_CONFIGS = {
    "mtm": [
        np.zeros(7),
        np.array([0.3, 0.8, -0.5, 1.0, 0.5, 0.3, 1.0]),
        np.array([-0.8, 0.1, 0.4, -1.0, 2.0, -0.5, -3.0]),
        np.array([0.5, 1.0, -0.7, 2.5, -1.2, 0.6, 5.0]),
    ],
    "psm": [
        np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0]),
        np.array([0.8, -0.6, 0.2, 1.0, 0.7, -0.9]),
        np.array([-1.2, 0.7, 0.05, -2.0, -1.0, 1.0]),
    ],
}


def _hold(name: str, q0: np.ndarray, comp_model: pin.Model | None, seconds: float = 2.0) -> float:
    """Tool drift [m] after `seconds` of τ = g(q) from comp_model (None: no compensation),
    applied as ctrl every 1 ms step; joint damping and Coulomb friction set to zero."""
    m = mj_model(name)
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
    start = d.site_xpos[tool].copy()
    pd = comp_model.createData() if comp_model is not None else None
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for _ in range(round(seconds / m.opt.timestep)):
        if comp_model is not None:
            tau = pin.computeGeneralizedGravity(comp_model, pd, d.qpos)
            assert np.all((lo < tau) & (tau < hi)), "gravity torque would be clipped by ctrlrange"
            d.ctrl[:] = tau
        mujoco.mj_step(m, d)
    return float(np.linalg.norm(d.site_xpos[tool] - start))


@pytest.mark.parametrize("name", ["mtm", "psm"])
def test_gravity_compensation_holds_the_arm_still(name: str) -> None:
    for q0 in HOLD_CONFIGS[name]:
        assert _hold(name, q0, pin_model(name)) < 1e-4, q0


def test_hold_test_detects_a_wrong_gravity_model() -> None:
    # Controls: without compensation, or with a 5 % too light model, the MTM visibly moves.
    q0 = HOLD_CONFIGS["mtm"][1]
    assert _hold("mtm", q0, None, seconds=0.5) > 1e-2
    light = pin_model("mtm").copy()
    for i in range(1, light.njoints):
        light.inertias[i] = pin.Inertia(
            0.95 * light.inertias[i].mass, light.inertias[i].lever, light.inertias[i].inertia
        )
    assert _hold("mtm", q0, light) > 1e-3
