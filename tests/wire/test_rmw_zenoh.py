"""rmw_zenoh and zenoh-bridge-ros2dds helpers (seed 301).

Reference keys are the ones rmw_zenoh documents (std_msgs/String on /chatter) and a public
TwistStamped key; the hashes are computed by rosbags from the Jazzy store.
"""

from __future__ import annotations

import struct

import pytest
import zenoh
import zenoh.ext as zext
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from hal.crtk.errors import InvalidFieldError, MalformedMessageError
from hal.crtk.types import type_hash_rihs01
from hal.dvrk.rmw_zenoh import (
    ATTACHMENT_SIZE,
    HUMBLE_TYPE_HASH,
    RmwAttachment,
    bridge_key,
    bridge_topic,
    dds_type_name,
    decode_attachment,
    encode_attachment,
    rmw_zenoh_data_key,
)

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
TWIST_STAMPED_HASH = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"


def test_dds_type_names() -> None:
    assert dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"
    assert dds_type_name("sensor_msgs/JointState") == "sensor_msgs::msg::dds_::JointState_"
    assert dds_type_name("crtk_msgs/msg/OperatingState") == "crtk_msgs::msg::dds_::OperatingState_"
    for bad in ("String", "std_msgs/msg/", "a/b/c/d", "std_msgs/foo/String", "std-msgs/String"):
        with pytest.raises(InvalidFieldError):
            dds_type_name(bad)


def test_data_keys_match_rmw_zenoh() -> None:
    assert type_hash_rihs01("std_msgs/msg/String") == STRING_HASH
    assert type_hash_rihs01("geometry_msgs/msg/TwistStamped") == TWIST_STAMPED_HASH
    key = rmw_zenoh_data_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH)
    assert key == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    key = rmw_zenoh_data_key(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH)
    assert key == f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    js_hash = type_hash_rihs01("sensor_msgs/msg/JointState")
    key = rmw_zenoh_data_key(42, "/PSM1/measured_js", "sensor_msgs/msg/JointState", js_hash)
    assert key == f"42/PSM1/measured_js/sensor_msgs::msg::dds_::JointState_/{js_hash}"
    assert str(zenoh.KeyExpr(key)) == key
    humble = rmw_zenoh_data_key(0, "/PSM1/servo_jp", "sensor_msgs/msg/JointState", HUMBLE_TYPE_HASH)
    assert humble == "0/PSM1/servo_jp/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"


@pytest.mark.parametrize(
    ("domain", "topic", "type_hash"),
    [
        (233, "/chatter", STRING_HASH),
        (-1, "/chatter", STRING_HASH),
        (True, "/chatter", STRING_HASH),
        (0, "chatter", STRING_HASH),
        (0, "/chatter/", STRING_HASH),
        (0, "//chatter", STRING_HASH),
        (0, "/a__b", STRING_HASH),
        (0, "/1abc", STRING_HASH),
        (0, "/a/*", STRING_HASH),
        (0, "/chatter", "RIHS01_abc"),
        (0, "/chatter", STRING_HASH.upper()),
        (0, "/chatter", ""),
    ],
)
def test_invalid_data_key_inputs(domain: int, topic: str, type_hash: str) -> None:
    with pytest.raises(InvalidFieldError, match="valid"):
        rmw_zenoh_data_key(domain, topic, "std_msgs/msg/String", type_hash)


def test_attachment_layout() -> None:
    gid = bytes(range(16))
    data = encode_attachment(RmwAttachment(1, 2, gid))
    assert len(data) == ATTACHMENT_SIZE == 33
    assert data == struct.pack("<qq", 1, 2) + b"\x10" + gid
    # Same bytes as zenoh-ext's own serializer for (int64, int64, bytes), which rmw_zenoh uses.
    assert data == zext.z_serialize((zext.Int64(1), zext.Int64(2), gid)).to_bytes()


@seed(301)
@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    st.integers(-(2**63), 2**63 - 1),
    st.integers(-(2**63), 2**63 - 1),
    st.binary(min_size=16, max_size=16),
)
def test_attachment_round_trip(seq: int, stamp: int, gid: bytes) -> None:
    att = RmwAttachment(seq, stamp, gid)
    data = encode_attachment(att)
    assert decode_attachment(data) == att
    assert decode_attachment(bytearray(data)) == att
    assert data == zext.z_serialize((zext.Int64(seq), zext.Int64(stamp), gid)).to_bytes()


def test_bad_attachments_are_rejected() -> None:
    good = encode_attachment(RmwAttachment(1, 2, b"\x00" * 16))
    for bad in (None, b"", good[:-1], good + b"\x00", good[:16] + b"\x18" + good[17:]):
        with pytest.raises(MalformedMessageError):
            decode_attachment(bad)
    for args in ((2**63, 0, b"\x00" * 16), (0, 0, b"\x00" * 24), (0, 0.5, b"\x00" * 16)):
        with pytest.raises(InvalidFieldError):
            RmwAttachment(*args)


def test_bridge_mapping() -> None:
    assert bridge_key("/PSM1/measured_js") == "PSM1/measured_js"
    assert bridge_key("/MTMR/body/servo_cf", "site/rig1") == "site/rig1/MTMR/body/servo_cf"
    assert bridge_topic("site/rig1/MTMR/body/servo_cf", "site/rig1") == "/MTMR/body/servo_cf"
    assert bridge_topic("PSM1/measured_js") == "/PSM1/measured_js"
    for prefix in ("/site", "site/", "si*te", "a//b"):
        with pytest.raises(InvalidFieldError):
            bridge_key("/PSM1/measured_js", prefix)
    with pytest.raises(InvalidFieldError):
        bridge_topic("other/PSM1/measured_js", "site")
    with pytest.raises(InvalidFieldError):
        bridge_key("PSM1/measured_js")
