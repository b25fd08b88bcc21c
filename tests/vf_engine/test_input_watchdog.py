"""The VF engine's input watchdog: which slave, trocar and master states may drive a force.

``_inputs`` is the engine node's translation of the newest messages into core inputs; a
stale or future-stamped slave state must not render a force, a stale or future-stamped
trocar state must not count as contact, and a master that reports its command stale must
make the engine start again from zero stiffness.
"""

from __future__ import annotations

import pytest

from pvf.messages import MasterState, SlaveState, TrocarState
from pvf.node import is_fresh
from services.vf_engine.io_types import Mode
from services.vf_engine.node import EngineNodeConfig, _inputs

T = 1.0  # engine tick [s]
CFG = EngineNodeConfig()  # input_timeout_s = 0.03 s


def _master(fresh: bool = True) -> MasterState:
    zero = (0.0, 0.0, 0.0)
    return MasterState(
        t_s=T, seq=0, x_m=zero, xdot_m_per_s=zero, f_h_hat_n=zero, f_vf_n=zero,
        spring_energy_j=0.0, damping_power_w=0.0, ticks=1000, work_j=0.0, dissipated_j=0.0,
        stiffness_n_per_m=0.0, dt_s=0.001, command_seq=3, command_fresh=fresh,
    )  # fmt: skip


def _slave(t_s: float) -> SlaveState:
    zero = (0.0, 0.0, 0.0)
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    return SlaveState(
        t_s=t_s, seq=0, teleop_state="following", tip_m=zero, scale=0.2,
        rotation_slave_from_master=eye, master_anchor_m=zero, slave_anchor_m=zero,
    )  # fmt: skip


def _trocar(t_s: float) -> TrocarState:
    return TrocarState(
        t_s=t_s, seq=0, force_n=(0.0, 0.0, 1.0), norm_n=1.0, contact=True, taring=False,
        rejected=0,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("age_s", "fresh"),
    [(0.0, True), (0.029, True), (0.031, False), (-0.029, True), (-0.031, False), (-4.0, False)],
)
def test_a_sample_is_fresh_only_within_the_timeout_either_side(age_s: float, fresh: bool):
    assert is_fresh(T, T - age_s, 0.03) is fresh


@pytest.mark.parametrize("stamp_s", [T - 0.001, T + 0.001])
def test_current_states_drive_the_fixture(stamp_s: float):
    inp = _inputs(_master(), _slave(stamp_s), _trocar(stamp_s), Mode.POSE, False, CFG)
    assert inp.inputs_fresh and inp.contact and inp.master_rendering
    assert inp.contact_force_n[2] == 1.0


@pytest.mark.parametrize("stamp_s", [T - 0.5, T + 4.0])  # dead, or on another clock
def test_stale_or_future_states_neither_drive_a_force_nor_count_as_contact(stamp_s: float):
    inp = _inputs(_master(), _slave(stamp_s), _trocar(stamp_s), Mode.POSE, False, CFG)
    assert not inp.inputs_fresh
    assert not inp.contact
    assert not inp.contact_force_n.any()


def test_a_master_reporting_its_command_stale_is_passed_on():
    inp = _inputs(_master(fresh=False), _slave(T), _trocar(T), Mode.POSE, False, CFG)
    assert inp.inputs_fresh and not inp.master_rendering


@pytest.mark.parametrize(("sample_age_s", "contact"), [(0.02, True), (0.04, False)])
def test_a_held_trocar_state_is_as_old_as_its_raw_sample(sample_age_s: float, contact: bool):
    # After rejected raw samples the trocar service repeats its last output, stamped for
    # this tick (t_s) but carrying the raw sample's time: held within the watchdog, then
    # no contact.
    held = _trocar(T).model_copy(update={"sample_t_s": T - sample_age_s})
    inp = _inputs(_master(), _slave(T), held, Mode.POSE, False, CFG)
    assert inp.contact is contact
    assert bool(inp.contact_force_n[2] == 1.0) is contact


def test_the_tank_a_restarted_engine_goes_on_from_comes_from_the_master():
    inp = _inputs(_master(), _slave(T), _trocar(T), Mode.POSE, False, CFG)
    assert inp.predecessor_tank_j is None  # no command seen by the master: a first start
    ms = _master().model_copy(update={"engine_tank_j": 0.004})
    assert _inputs(ms, _slave(T), _trocar(T), Mode.POSE, False, CFG).predecessor_tank_j == 0.004


def test_the_teleop_map_is_reused_while_the_slave_map_is_unchanged():
    # Built (and its rotation checked) once per map, not twice per VF tick; a clutch
    # (new anchors) gives a new map at once.
    a = _inputs(_master(), _slave(T), _trocar(T), Mode.POSE, False, CFG).teleop
    b = _inputs(_master(), _slave(T + 0.005), _trocar(T), Mode.POSE, False, CFG).teleop
    clutched = _slave(T).model_copy(update={"slave_anchor_m": (0.0, 0.01, 0.0)})
    c = _inputs(_master(), clutched, _trocar(T), Mode.POSE, False, CFG).teleop
    assert a is b
    assert c is not a and c.slave_anchor_m.tolist() == [0.0, 0.01, 0.0]
