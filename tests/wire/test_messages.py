"""Own message schemas: round trip, and rejection of malformed or non-finite payloads."""

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pvf.messages import (
    ALL_MESSAGES,
    SCHEMA_VERSION,
    FixtureCommandMsg,
    FixtureGeometry,
    MasterState,
    MessageError,
    ModeCommand,
    SimTick,
    SimTruth,
    SlaveState,
    TareCommand,
    TrocarState,
    VFState,
    decode,
    encode,
)

MASTER = MasterState(
    t_s=1.0,
    seq=3,
    x_m=(0.1, 0.2, 0.3),
    xdot_m_per_s=(0.0, 0.0, 0.0),
    f_h_hat_n=(1.0, 2.0, 3.0),
    f_vf_n=(0.0, 0.0, 0.0),
    spring_energy_j=0.0,
    damping_power_w=0.0,
    ticks=1,
    work_j=0.0,
    dissipated_j=0.0,
    stiffness_n_per_m=0.0,
    dt_s=0.001,
    command_seq=-1,
    command_fresh=False,
)


def test_round_trip():
    assert decode(MasterState, encode(MASTER)) == MASTER


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("x_m", [0.1, 0.2], "x_m"),
        ("x_m", "NaN", "x_m"),
        ("spring_energy_j", -1.0, "spring_energy_j"),
        # Bounded so that what is computed from them cannot overflow (fuzz findings: a
        # position at 1e200 m killed the engine, work sums of ±1.5e308 J its tank).
        ("x_m", [1e200, 0.0, 0.0], "x_m"),
        ("work_j", 1.5e308, "work_j"),
        ("dissipated_j", 2e9, "dissipated_j"),
        ("v", SCHEMA_VERSION + 1, "v"),
        ("seq", -5, "seq"),
        ("bogus", 1, "bogus"),
    ],
)
def test_malformed_payloads_are_rejected_naming_the_field(field, value, needle):
    data = json.loads(encode(MASTER))
    data[field] = value
    raw = json.dumps(data).replace('"NaN"', "NaN").encode()
    with pytest.raises(MessageError, match=needle):
        decode(MasterState, raw)


def test_a_fixture_command_damping_beyond_its_bound_is_rejected_naming_it():
    # The master takes the damping as a floor (the tank's charging damper) and bounds it
    # itself; the wire refuses what no engine sends (its config allows ≤ 50 N s/m).
    cmd = _valid_examples()[FixtureCommandMsg]
    data = json.loads(encode(cmd))
    data["damping_n_s_per_m"] = 2e3
    with pytest.raises(MessageError, match="damping_n_s_per_m"):
        decode(FixtureCommandMsg, json.dumps(data).encode())


def test_non_finite_is_rejected_even_when_json_allows_it():
    raw = encode(MASTER).replace(b'"x_m":[0.1', b'"x_m":[Infinity')
    with pytest.raises(MessageError, match="x_m"):
        decode(MasterState, raw)


def test_garbage_and_wrong_type():
    with pytest.raises(MessageError):
        decode(ModeCommand, b"\x00\x01garbage")
    with pytest.raises(MessageError, match="mode"):
        decode(ModeCommand, b'{"v":1,"t_s":0,"seq":0,"mode":"turbo"}')
    with pytest.raises(MessageError):
        decode(FixtureCommandMsg, encode(MASTER))


def test_every_schema_has_a_json_schema_for_the_logs():
    for model in ALL_MESSAGES:
        schema = model.model_json_schema()
        assert schema["type"] == "object" and "t_s" in schema["properties"]


# Fuzzing: whatever arrives, decode either returns a valid message (which round-trips) or
# raises MessageError, the one error the inboxes count; never another exception type.
_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=12,
)


def _decoded_or_rejected(model, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    try:
        msg = decode(model, raw)
    except MessageError:
        return
    assert type(msg) is model and decode(model, encode(msg)) == msg


def _valid_examples() -> dict[type, object]:
    """One valid message of every schema (the fuzz starts from these)."""
    z3, eye = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    head = {"t_s": 1.0, "seq": 2}
    return {
        MasterState: MASTER,
        FixtureCommandMsg: FixtureCommandMsg(
            **head, x_d_m=z3, projector=eye, stiffness_n_per_m=600.0,
            damping_n_s_per_m=60.0, tank_energy_j=0.01,
        ),
        TrocarState: TrocarState(
            **head, sample_t_s=0.999, force_n=(0.0, 0.0, 1.0), norm_n=1.0, contact=True,
            taring=False, rejected=3, wrong_frame=1, last_error="stamp not after the last",
        ),
        SlaveState: SlaveState(
            **head, teleop_state="following", tip_m=z3, scale=0.2,
            rotation_slave_from_master=eye, master_anchor_m=z3, slave_anchor_m=z3,
        ),
        ModeCommand: ModeCommand(**head, mode="geometry"),
        TareCommand: TareCommand(**head),
        VFState: VFState(
            **head, mode="pose", phase="active", fixture_version=4, beta_space=1.0,
            beta_time=0.5, k_desired_n_per_m=600.0, k_n_per_m=300.0, stiffness_held=False,
            motion_scale=1.0, tank_energy_j=0.008, tank_underflows=0, n_points=50,
            distance_m=0.001, fixture_origin_m=z3,
        ),
        FixtureGeometry: FixtureGeometry(
            **head, version=4, kind="curve", samples_m=(z3, (0.01, 0.0, 0.0)), points_m=(z3,)
        ),
        SimTick: SimTick(**head, tick=1000),
        SimTruth: SimTruth(
            **head, hand_force_n=z3, contact_force_n=z3, phantom_position_m=z3,
            psm_tip_m=z3, mtm_handle_m=z3,
        ),
    }  # fmt: skip


EXAMPLES = _valid_examples()


def test_the_fuzz_starts_from_a_valid_message_of_every_schema():
    assert set(EXAMPLES) == set(ALL_MESSAGES)
    for model, msg in EXAMPLES.items():
        assert decode(model, encode(msg)) == msg  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None, derandomize=True)  # reproducible
@given(model=st.sampled_from(ALL_MESSAGES), data=st.data(), value=_JSON)
def test_one_fuzzed_field_of_every_schema_decodes_or_is_rejected(model, data, value):
    obj = json.loads(encode(EXAMPLES[model]))  # type: ignore[arg-type]
    field = data.draw(st.sampled_from(sorted(obj)) | st.text(max_size=6))
    obj[field] = value
    _decoded_or_rejected(model, json.dumps(obj).encode())


@settings(max_examples=200, deadline=None, derandomize=True)  # reproducible
@given(model=st.sampled_from(ALL_MESSAGES), data=st.data())
def test_fuzzed_objects_of_every_schema_decode_or_are_rejected(model, data):
    names = list(model.model_json_schema()["properties"])
    keys = st.sampled_from(names) | st.text(max_size=6)
    obj = data.draw(st.dictionaries(keys, _JSON, max_size=len(names) + 2))
    _decoded_or_rejected(model, json.dumps(obj).encode())


@settings(max_examples=300, deadline=None, derandomize=True)  # reproducible
@given(cut=st.integers(0, 400), junk=st.binary(max_size=8), at=st.integers(0, 400))
def test_fuzzed_bytes_of_a_valid_message_decode_or_are_rejected(cut, junk, at):
    raw = encode(MASTER)
    _decoded_or_rejected(MasterState, raw[:cut])  # truncated
    _decoded_or_rejected(MasterState, raw[:at] + junk + raw[at:])  # bytes inserted


def test_integers_beyond_int64_are_rejected():
    # Found probing the decoder by hand: an unbounded JSON integer passed validation, to
    # fail later in a reader that holds int64 (numpy, the logs). Every int field of every
    # schema, at the bound and one past it.
    checked = 0
    for model, msg in EXAMPLES.items():
        for name, value in json.loads(encode(msg)).items():  # type: ignore[arg-type]
            if type(value) is not int or name == "v":
                continue
            checked += 1
            obj = json.loads(encode(msg))  # type: ignore[arg-type]
            obj[name] = 2**63 - 1
            assert getattr(decode(model, json.dumps(obj).encode()), name) == 2**63 - 1
            obj[name] = 2**63
            with pytest.raises(MessageError, match=name):
                decode(model, json.dumps(obj).encode())
    assert checked >= 20  # seq of every schema, counters, versions, ticks


def test_status_names_what_the_trocar_rejected():
    from pvf.cli.status_view import _trocar_line

    state = TrocarState(
        t_s=1.0, seq=0, sample_t_s=0.25, force_n=(0.0, 0.0, 0.0), norm_n=0.0, contact=False,
        taring=True, rejected=750, wrong_frame=750,
        last_error="wrench in frame 'ati'; expected 'PSM1'",
    )  # fmt: skip
    line = _trocar_line(encode(state))
    assert "values 750 ms old" in line and "750 in a wrong frame" in line
    assert "expected 'PSM1'" in line and "taring" in line
    assert "unreadable" in _trocar_line(b"{}")


def test_status_says_when_the_psm_takes_no_commands():
    # The slave stops commanding a PSM whose operating state says it is not ready; the
    # operator sees it in `pvf status` (SlaveState.arm_ready, schema version 3). A version
    # 2 state, without the field, reads as ready.
    from pvf.cli.status_view import _slave_line

    z3, eye = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    state = SlaveState(
        t_s=1.0, seq=0, teleop_state="disabled", tip_m=z3, scale=0.2,
        rotation_slave_from_master=eye, master_anchor_m=z3, slave_anchor_m=z3, arm_ready=False,
    )  # fmt: skip
    assert "PSM not ready" in _slave_line(encode(state)) and "teleop disabled" in _slave_line(
        encode(state)
    )
    v2 = json.loads(encode(state.model_copy(update={"arm_ready": True})))
    del v2["arm_ready"]
    v2["v"] = 2
    assert decode(SlaveState, json.dumps(v2).encode()).arm_ready is True


def test_status_says_when_the_mtm_takes_no_commands():
    # The master sends nothing to an MTM whose operating state says it is not ready
    # (MasterState.arm_ready, schema version 4). A version 3 state, without the field,
    # reads as ready.
    from pvf.cli.status_view import _master_line

    state = MASTER.model_copy(update={"arm_ready": False})
    assert "MTM not ready" in _master_line(encode(state))
    assert "MTM ready" in _master_line(encode(MASTER)) and "unreadable" in _master_line(b"{}")
    v3 = json.loads(encode(MASTER))
    del v3["arm_ready"]
    v3["v"] = 3
    assert decode(MasterState, json.dumps(v3).encode()).arm_ready is True
