"""Own message schemas: round trip, and rejection of malformed or non-finite payloads."""

import json

import pytest

from pvf.messages import (
    ALL_MESSAGES,
    FixtureCommandMsg,
    MasterState,
    MessageError,
    ModeCommand,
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
        ("v", 2, "v"),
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
