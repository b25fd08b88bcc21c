"""Teleoperation state machine: align before follow, scale, clutch re-anchoring, presence."""

import math

import numpy as np
import pytest

from services.slave.teleop import TeleopCore, TeleopState
from services.slave.teleop_map import TeleopMap
from services.vf_engine.errors import InvalidInputError
from services.vf_engine.so3 import exp_so3

I3 = np.eye(3)


def step(core, mtm_p, psm_p, mtm_R=I3, psm_R=I3, clutch=False, present=True, fresh=True):
    return core.update(
        np.asarray(mtm_p, float), mtm_R, np.asarray(psm_p, float), psm_R, clutch, present, fresh
    )


def test_follows_at_the_scale_after_alignment():
    core = TeleopCore()
    out = step(core, [0, 0, 0], [0.1, 0.0, -0.1], mtm_R=exp_so3(np.array([0, 0, math.radians(10)])))
    assert out.state is TeleopState.ALIGNING and out.target_position_m is None
    out = step(core, [0, 0, 0], [0.1, 0.0, -0.1])
    assert out.state is TeleopState.FOLLOWING
    out = step(core, [0.05, -0.02, 0.01], [0.1, 0.0, -0.1])
    assert np.allclose(out.target_position_m, [0.1 + 0.01, -0.004, -0.1 + 0.002], atol=1e-15)


def test_clutch_holds_and_reanchors():
    core = TeleopCore()
    step(core, [0, 0, 0], [0, 0, 0])
    step(core, [0.05, 0, 0], [0.01, 0, 0])
    out = step(core, [0.10, 0, 0], [0.01, 0, 0], clutch=True)
    assert out.state is TeleopState.CLUTCHED and out.target_position_m is None
    out = step(core, [-0.2, 0, 0], [0.01, 0, 0])  # released far away: no jump
    assert out.state is TeleopState.FOLLOWING
    assert np.allclose(out.target_position_m, [0.01, 0, 0], atol=1e-15)
    m = out.teleop_map
    assert m.scale == pytest.approx(0.2) and np.allclose(m.master_anchor_m, [-0.2, 0, 0])


def test_operator_absent_or_stale_master_disables():
    core = TeleopCore()
    step(core, [0, 0, 0], [0, 0, 0])
    assert step(core, [0.01, 0, 0], [0, 0, 0], present=False).state is TeleopState.DISABLED
    assert step(core, [0.01, 0, 0], [0, 0, 0], fresh=False).target_position_m is None
    assert step(core, [0.01, 0, 0], [0, 0, 0]).state is TeleopState.FOLLOWING


def test_map_round_trip():
    core = TeleopCore(rotation_slave_from_master=exp_so3(np.array([0.1, 0.2, 0.3])))
    out = step(core, [0.01, 0.02, 0.03], [0.1, 0.1, 0.1], psm_R=core.rotation_slave_from_master)
    rng = np.random.default_rng(5)
    for x in rng.normal(size=(20, 3)):
        assert np.allclose(out.teleop_map.to_master(out.teleop_map.to_slave(x)), x, atol=1e-12)


def test_relative_orientation_engages_without_alignment():
    from services.slave.teleop import TeleopConfig

    core = TeleopCore(config=TeleopConfig(relative_orientation=True))
    R_m = exp_so3(np.array([0.0, 0.0, 0.7]))  # 40° away from the PSM
    out = step(core, [0, 0, 0], [0, 0, 0], mtm_R=R_m)
    assert out.state is TeleopState.FOLLOWING
    twist = exp_so3(np.array([0.1, 0.0, 0.0]))
    out = step(core, [0, 0, 0], [0, 0, 0], mtm_R=R_m @ twist)
    # The PSM turns by the MTM's relative rotation, expressed through the offset.
    assert np.allclose(out.target_rotation, R_m @ twist @ R_m.T, atol=1e-12)


@pytest.mark.parametrize("aligning_first", [False, True])
def test_a_clutch_release_follows_only_once_the_orientations_agree(aligning_first):
    # Absolute orientation: the MTM turns 40° while clutched (or the clutch is pressed
    # while still aligning); on release the PSM must not swing to it: it waits, aligning,
    # until the MTM is back within 5°.
    core = TeleopCore()
    turned = exp_so3(np.array([0.0, 0.0, math.radians(40.0)]))
    if aligning_first:
        assert step(core, [0, 0, 0], [0, 0, 0], mtm_R=turned).state is TeleopState.ALIGNING
    else:
        assert step(core, [0, 0, 0], [0, 0, 0]).state is TeleopState.FOLLOWING
    assert step(core, [0, 0, 0], [0, 0, 0], mtm_R=turned, clutch=True).state is (
        TeleopState.CLUTCHED
    )
    out = step(core, [0, 0, 0], [0, 0, 0], mtm_R=turned)
    assert out.state is TeleopState.ALIGNING and out.target_rotation is None
    assert math.degrees(out.alignment_error_rad) == pytest.approx(40.0, abs=1e-9)
    near = exp_so3(np.array([0.0, 0.0, math.radians(3.0)]))
    assert step(core, [0, 0, 0], [0, 0, 0], mtm_R=near).state is TeleopState.FOLLOWING


def test_teleop_map_is_immutable_and_its_floats_mirror_its_arrays():
    # The engine's float path reads the map's floats, taken once per map: so the map
    # keeps read-only copies, and a caller's later edits cannot desync the two.
    R = exp_so3(np.array([0.1, 0.2, 0.3]))
    anchor_m, anchor_s = np.array([0.1, 0.0, -0.1]), np.array([0.0, 0.02, 0.03])
    tm = TeleopMap(1, R, anchor_m, anchor_s)
    R[0, 0] = anchor_m[0] = anchor_s[0] = 9.0  # the caller's arrays, not the map's
    f = tm.floats
    assert f.rotation == tuple(tm.rotation_slave_from_master.ravel().tolist())
    assert f.rotation[0] != 9.0 and f.master_anchor_m[0] == 0.1 and f.slave_anchor_m[0] == 0.0
    assert f.scale == 1.0 and type(f.scale) is float
    for a in (tm.rotation_slave_from_master, tm.master_anchor_m, tm.slave_anchor_m):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0


@pytest.mark.parametrize("name", ["master_anchor_m", "slave_anchor_m"])
@pytest.mark.parametrize("bad", [[0.0, 0.0], [0.0, math.nan, 0.0], [math.inf, 0.0, 0.0]])
def test_teleop_map_rejects_an_anchor_that_is_no_finite_position(name, bad):
    with pytest.raises(InvalidInputError, match=f"{name} must be a finite \\(3,\\) position"):
        TeleopMap(**{name: np.array(bad)})


def test_teleop_map_rejects_a_reflection():
    # Review finding: RᵀR = I passed for diag(1, 1, −1); a slave state carrying it was
    # accepted by the engine, while the slave's own config refused it.
    with pytest.raises(InvalidInputError, match=r"det \+1"):
        TeleopMap(rotation_slave_from_master=np.diag([1.0, 1.0, -1.0]))
