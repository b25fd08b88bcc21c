"""Key expressions: exact CRTK names, namespaces, validation, no collisions (seed 201)."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from hal.dvrk.rmw_zenoh import bridge_key
from pvf.keys import InvalidKeyError, Keys

DEFAULT = {
    "mtm.measured_js": "MTMR/measured_js",
    "mtm.measured_cp": "MTMR/measured_cp",
    "mtm.measured_cv": "MTMR/measured_cv",
    "mtm.servo_jf": "MTMR/servo_jf",
    "mtm.body_servo_cf": "MTMR/body/servo_cf",
    "mtm.operating_state": "MTMR/operating_state",
    "mtm.hold": "MTMR/hold",
    "psm.measured_js": "PSM1/measured_js",
    "psm.measured_cp": "PSM1/measured_cp",
    "psm.servo_jp": "PSM1/servo_jp",
    "psm.servo_cp": "PSM1/servo_cp",
    "psm.operating_state": "PSM1/operating_state",
    "psm.hold": "PSM1/hold",
    "footpedals.coag": "footpedals/coag",
    "footpedals.clutch": "footpedals/clutch",
    "footpedals.operator_present": "console/operator_present",
    "trocar.measured_cf": "trocar/measured_cf",
    "pvf.vf_command": "pvf/vf/command",
    "pvf.vf_state": "pvf/vf/state",
    "pvf.vf_fixture": "pvf/vf/fixture",
    "pvf.trocar_tare": "pvf/trocar/tare",
    "pvf.master_state": "pvf/master/state",
    "pvf.slave_state": "pvf/slave/state",
    "pvf.trocar_state": "pvf/trocar/state",
    "pvf.sim_truth": "pvf/sim/truth",
    "pvf.sim_tick": "pvf/sim/tick",
    "pvf.mode": "pvf/mode",
    "pvf.telemetry": "pvf/telemetry",
}


def test_default_keys_are_the_crtk_names() -> None:
    keys = Keys()
    assert keys.all_topics() == DEFAULT
    assert keys.alive("vf_engine") == "pvf/alive/vf_engine"
    # With no namespace, device keys are what zenoh-bridge-ros2dds makes of the dVRK topics.
    assert keys.psm.measured_js == bridge_key("/PSM1/measured_js")
    assert keys.mtm.body_servo_cf == bridge_key("/MTMR/body/servo_cf")


def test_namespace_and_arm_names() -> None:
    keys = Keys(namespace="lab/rig2", mtm_name="MTML", psm_name="PSM2")
    assert keys.mtm.servo_jf == "lab/rig2/MTML/servo_jf"
    assert keys.psm.servo_cp == "lab/rig2/PSM2/servo_cp"
    assert keys.footpedals.coag == "lab/rig2/footpedals/coag"
    assert keys.footpedals.operator_present == "lab/rig2/console/operator_present"
    assert keys.pvf.sim_tick == "lab/rig2/pvf/sim/tick"
    assert keys.alive("master") == "lab/rig2/pvf/alive/master"
    assert keys.mtm_named("MTMR").measured_js == "lab/rig2/MTMR/measured_js"


@pytest.mark.parametrize(
    "namespace",
    ["/a", "a/", "a//b", "*", "a/**", "a/$*", "a?b", "a#b", "@ros2_lv", "a b", "-a", ".", "é"],
)
def test_invalid_namespaces_are_rejected(namespace: str) -> None:
    with pytest.raises(InvalidKeyError, match="valid"):
        Keys(namespace=namespace)


def test_invalid_arm_and_service_names_are_rejected() -> None:
    with pytest.raises(InvalidKeyError, match="MTMR, MTML"):
        Keys(mtm_name="MTM1")
    with pytest.raises(InvalidKeyError, match="PSM1"):
        Keys(psm_name="ECM")
    with pytest.raises(InvalidKeyError):
        Keys().alive("a/b")
    with pytest.raises(InvalidKeyError):
        Keys().alive("*")


chunk = st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,6}", fullmatch=True)


@seed(201)
@settings(max_examples=80, deadline=None, derandomize=True)
@given(st.lists(chunk, min_size=0, max_size=3))
def test_namespaced_keys_are_valid_canonical_and_prefixed(chunks: list[str]) -> None:
    ns = "/".join(chunks)
    keys = Keys(namespace=ns)
    topics = keys.all_topics()
    assert len(set(topics.values())) == len(topics)  # no two topics share a key
    for name, key in topics.items():
        assert key == (f"{ns}/{DEFAULT[name]}" if ns else DEFAULT[name])
        assert str(zenoh.KeyExpr(key)) == key  # valid and already canonical
    alive = zenoh.KeyExpr(keys.alive_all)
    assert alive.intersects(zenoh.KeyExpr(keys.alive("trocar_sensor")))
    assert not any(alive.intersects(zenoh.KeyExpr(k)) for k in topics.values())


def test_different_namespaces_never_intersect() -> None:
    a, b = Keys(namespace="rig1"), Keys(namespace="rig2")
    for key_a in a.all_topics().values():
        for key_b in b.all_topics().values():
            assert not zenoh.KeyExpr(key_a).intersects(zenoh.KeyExpr(key_b))
