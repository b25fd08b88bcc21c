"""The wire form of every message is pinned to ``SCHEMA_VERSION``.

A change to a field's name, type, bounds or default changes the fingerprint below and fails
here until the version is bumped (and the fingerprints recorded again), so that a reader
of another version rejects the message by its version, not field by field, and older logs
are read on purpose (``READABLE_VERSIONS``). The wire form is each field's name, type,
bounds and default, read from the models themselves (not pydantic's JSON Schema, whose
layout may change between pydantic releases); descriptions are left out: editing one is
not a wire change.
"""

from __future__ import annotations

import hashlib
import json
import typing
from typing import Any

import pytest
from pydantic.fields import FieldInfo

from pvf.messages import (
    ALL_MESSAGES,
    READABLE_VERSIONS,
    SCHEMA_VERSION,
    MasterState,
    MessageError,
    _Msg,
    decode,
)

# Recorded with SCHEMA_VERSION = 6 (see fingerprint()): version 5 bounded
# FixtureCommandMsg's damping, version 6 adds TrocarState.untared (each version changes
# every model's fingerprint through the version field's Literal).
FINGERPRINTS_V6 = {
    "MasterState": "0e989d3ba034",
    "FixtureCommandMsg": "15e87658416d",
    "TrocarState": "98c0339a5ef4",
    "SlaveState": "bb669c43a605",
    "ModeCommand": "c806a51d6d65",
    "TareCommand": "c25b5c5fcfdc",
    "VFState": "9669b265d79f",
    "FixtureGeometry": "5ed304242ecf",
    "SimTick": "2c953882f6ea",
    "SimTruth": "07e937b8bb9a",
}


def _type_form(annotation: Any) -> str:
    """A field's type with its bounds, without prose (the descriptions of nested fields)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        bounds = []
        for extra in annotation.__metadata__:
            bounds += extra.metadata if isinstance(extra, FieldInfo) else [extra]
        return f"{_type_form(args[0])}{bounds!r}"
    if origin is typing.Literal:
        return f"Literal{args!r}"
    if origin is None:
        return getattr(annotation, "__name__", repr(annotation))
    return f"{getattr(origin, '__name__', repr(origin))}[{', '.join(map(_type_form, args))}]"


def wire_form(model: type[_Msg]) -> list[str]:
    """Each field's name, type, bounds and default (or that it is required)."""
    return [
        f"{name}: {_type_form(f.annotation)}{f.metadata!r}"
        f" = {'<required>' if f.is_required() else repr(f.default)}"
        for name, f in model.model_fields.items()
    ]


def fingerprint(model: type[_Msg]) -> str:
    """12 hex digits of the sha256 of the wire form and the model's parse settings."""
    text = "\n".join([repr(sorted(model.model_config.items())), *wire_form(model)])
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def test_wire_forms_are_those_recorded_for_this_version():
    assert SCHEMA_VERSION == 6, "a new version: record FINGERPRINTS_V<n> for it here"
    found = {model.__name__: fingerprint(model) for model in ALL_MESSAGES}
    changed = {name: fp for name, fp in found.items() if FINGERPRINTS_V6.get(name) != fp}
    assert not changed, (
        f"wire form changed for {sorted(changed)}: bump SCHEMA_VERSION in pvf/messages.py, "
        f"keep the versions still readable in READABLE_VERSIONS, and record {changed}"
    )


def test_the_version_field_writes_the_current_version_and_reads_the_readable_ones():
    field = _Msg.model_fields["v"]
    assert field.default == SCHEMA_VERSION
    assert typing.get_args(field.annotation) == READABLE_VERSIONS
    assert max(READABLE_VERSIONS) == SCHEMA_VERSION


def _master_json(**changes: Any) -> bytes:
    data = {
        "t_s": 1.0,
        "seq": 0,
        "x_m": [0.1, 0.2, 0.3],
        "xdot_m_per_s": [0.0, 0.0, 0.0],
        "f_h_hat_n": [0.0, 0.0, 0.0],
        "f_vf_n": [0.0, 0.0, 0.0],
        "spring_energy_j": 0.0,
        "damping_power_w": 0.0,
        "ticks": 1,
        "work_j": 0.0,
        "dissipated_j": 0.0,
        "stiffness_n_per_m": 0.0,
        "dt_s": 0.001,
        "command_seq": -1,
        "command_fresh": False,
    }
    data.update(changes)
    return json.dumps(data).encode()


def test_a_version_1_state_without_the_later_fields_is_read_with_their_defaults():
    # The form a master of version 1 sent before input health, meter ids and shares.
    msg = decode(MasterState, _master_json(v=1))
    assert msg.v == 1
    assert (msg.inputs_rejected, msg.meter_id, msg.fixture_share) == (0, 0, 1.0)
    assert msg.engine_tank_j is None


@pytest.mark.parametrize("version", [0, SCHEMA_VERSION + 1, 99])
def test_other_versions_are_rejected_by_their_version(version: int):
    with pytest.raises(MessageError, match=r"MasterState: v: "):
        decode(MasterState, _master_json(v=version))


def test_a_version_4_fixture_command_is_read_and_its_damping_taken_as_a_floor():
    # Version 4 sent the critical damping 2 sqrt(m k), unused by its masters; version 5
    # takes the field as the least damping rendered, so a version 4 command renders the
    # critical damping it always did.
    from pvf.messages import FixtureCommandMsg

    raw = json.dumps(
        {"v": 4, "t_s": 1.0, "seq": 0, "x_d_m": [0.0, 0.0, 0.0],
         "projector": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "stiffness_n_per_m": 600.0,
         "damping_n_s_per_m": 60.0}
    ).encode()  # fmt: skip
    msg = decode(FixtureCommandMsg, raw)
    assert msg.v == 4 and msg.damping_n_s_per_m == 60.0


def test_a_version_5_trocar_state_is_read_as_not_untared():
    from pvf.messages import TrocarState

    raw = json.dumps(
        {"v": 5, "t_s": 1.0, "seq": 0, "force_n": [0.0, 0.0, 1.0], "norm_n": 1.0,
         "contact": True, "taring": False, "rejected": 0}
    ).encode()  # fmt: skip
    msg = decode(TrocarState, raw)
    assert msg.v == 5 and msg.untared is False
