"""Pure helpers to talk to a real dVRK's ROS 2 graph over Zenoh (SPEC §1).

Two ways ROS 2 topics appear on Zenoh:

- ``rmw_zenoh``: data key ``<ROS_DOMAIN_ID>/<topic without leading slash>/<DDS type
  name>/<type hash>``, e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66…``
  (Humble: ``TypeHashNotSupported``). Every sample carries an attachment (zenoh-ext
  serialisation): int64 sequence number LE, int64 source timestamp [ns] LE, then the
  16-byte publisher GID as a sequence (LEB128 length byte 16 + 16 bytes), 33 bytes in
  all; rmw_zenoh subscribers drop samples without it. (rmw_zenoh releases before the
  2025 "serialization format" change used string-keyed attachments; not supported.)
- ``zenoh-bridge-ros2dds``: ROS 2 topic ``/PSM1/measured_js`` is key
  ``[prefix/]PSM1/measured_js``; CDR passes through unchanged, no attachment.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Final

from hal.crtk.errors import InvalidFieldError, MalformedMessageError

HUMBLE_TYPE_HASH: Final = "TypeHashNotSupported"
GID_SIZE: Final = 16  # RMW_GID_STORAGE_SIZE since Iron; rmw_zenoh hard-codes 16 on Humble too
ATTACHMENT_SIZE: Final = 8 + 8 + 1 + GID_SIZE
MAX_DOMAIN_ID: Final = 232  # largest ROS_DOMAIN_ID ROS 2 accepts on Linux

_ATTACHMENT: Final = struct.Struct(f"<qqB{GID_SIZE}s")
_RIHS01: Final = re.compile(r"RIHS01_[0-9a-f]{64}")
_TOKEN: Final = r"[A-Za-z_][A-Za-z0-9_]*"
_TOPIC: Final = re.compile(rf"/{_TOKEN}(/{_TOKEN})*")
_ROS_TYPE: Final = re.compile(
    rf"(?P<pkg>{_TOKEN})/(?:(?P<kind>msg|srv|action)/)?(?P<name>{_TOKEN})"
)
_PREFIX: Final = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*(/[A-Za-z0-9_][A-Za-z0-9_.\-]*)*")


def dds_type_name(ros_type: str) -> str:
    """DDS type name: ``sensor_msgs/msg/JointState`` → ``sensor_msgs::msg::dds_::JointState_``.

    ``sensor_msgs/JointState`` (no ``msg``) is accepted too.
    """
    m = _ROS_TYPE.fullmatch(ros_type) if isinstance(ros_type, str) else None
    if m is None:
        raise InvalidFieldError(
            f"ROS type {ros_type!r} is invalid; valid: <package>/msg/<Name> or <package>/<Name>"
        )
    return f"{m['pkg']}::{m['kind'] or 'msg'}::dds_::{m['name']}_"


def check_type_hash(type_hash: str) -> str:
    """Return ``type_hash`` if it is ``RIHS01_<64 lowercase hex>`` or the Humble placeholder."""
    if type_hash != HUMBLE_TYPE_HASH and not (
        isinstance(type_hash, str) and _RIHS01.fullmatch(type_hash)
    ):
        raise InvalidFieldError(
            f"type hash {type_hash!r} is invalid; valid: RIHS01_<64 hex> or {HUMBLE_TYPE_HASH!r}"
        )
    return type_hash


def check_topic(topic: str) -> str:
    """Return ``topic`` if it is a fully qualified ROS 2 topic name (``/a/b``), else raise."""
    if not isinstance(topic, str) or not _TOPIC.fullmatch(topic) or "__" in topic:
        raise InvalidFieldError(
            f"topic {topic!r} is invalid; valid: fully qualified, e.g. /PSM1/measured_js "
            "(tokens [A-Za-z_][A-Za-z0-9_]*, no '__', no trailing slash)"
        )
    return topic


def rmw_zenoh_data_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The rmw_zenoh data key of a topic.

    ``type_hash`` is ``RIHS01_<hex>`` (Jazzy+, e.g. from ``hal.crtk.types.type_hash_rihs01``)
    or :data:`HUMBLE_TYPE_HASH`.
    """
    if isinstance(domain_id, bool) or not isinstance(domain_id, int):
        raise InvalidFieldError(f"domain_id {domain_id!r}; valid: an integer 0..{MAX_DOMAIN_ID}")
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise InvalidFieldError(f"domain_id {domain_id}; valid: 0..{MAX_DOMAIN_ID}")
    name = check_topic(topic)[1:]
    return f"{domain_id}/{name}/{dds_type_name(ros_type)}/{check_type_hash(type_hash)}"


@dataclass(frozen=True)
class RmwAttachment:
    """The attachment rmw_zenoh puts on every published sample."""

    sequence_number: int  # int64, per publisher, from 1
    source_timestamp_ns: int  # int64 [ns], publisher's wall clock
    gid: bytes  # 16 bytes, the publisher's GID

    def __post_init__(self) -> None:
        for name in ("sequence_number", "source_timestamp_ns"):
            value = getattr(self, name)
            is_int = isinstance(value, int) and not isinstance(value, bool)
            if not is_int or not -(2**63) <= value < 2**63:
                raise InvalidFieldError(f"{name} {value!r}; valid: an int64 integer")
        if not isinstance(self.gid, bytes) or len(self.gid) != GID_SIZE:
            raise InvalidFieldError(f"gid {self.gid!r}; valid: exactly {GID_SIZE} bytes")


def encode_attachment(attachment: RmwAttachment) -> bytes:
    """Serialise as rmw_zenoh does (33 bytes)."""
    a = attachment
    return _ATTACHMENT.pack(a.sequence_number, a.source_timestamp_ns, GID_SIZE, a.gid)


def decode_attachment(data: bytes | bytearray | memoryview | None) -> RmwAttachment:
    """Parse an rmw_zenoh attachment; raise ``MalformedMessageError`` if it is not one."""
    if data is None:
        raise MalformedMessageError("sample has no attachment; rmw_zenoh requires one")
    raw = bytes(data)
    if len(raw) != ATTACHMENT_SIZE:
        raise MalformedMessageError(
            f"rmw_zenoh attachment is {len(raw)} bytes; valid: exactly {ATTACHMENT_SIZE}"
        )
    seq, stamp, gid_len, gid = _ATTACHMENT.unpack(raw)
    if gid_len != GID_SIZE:
        raise MalformedMessageError(
            f"rmw_zenoh attachment GID length byte is {gid_len}; valid: {GID_SIZE}"
        )
    return RmwAttachment(seq, stamp, gid)


def bridge_key(topic: str, prefix: str = "") -> str:
    """zenoh-bridge-ros2dds key: ``/PSM1/measured_js`` → ``[prefix/]PSM1/measured_js``."""
    name = check_topic(topic)[1:]
    if prefix == "":
        return name
    if not _PREFIX.fullmatch(prefix):
        raise InvalidFieldError(
            f"bridge prefix {prefix!r} is invalid; valid: chunks of [A-Za-z0-9_.-] joined by '/', "
            "no leading/trailing slash, no wildcards"
        )
    return f"{prefix}/{name}"


def bridge_topic(key: str, prefix: str = "") -> str:
    """Inverse of :func:`bridge_key`: ``[prefix/]PSM1/measured_js`` → ``/PSM1/measured_js``."""
    if prefix:
        bridge_key("/x", prefix)  # validates the prefix
        if not key.startswith(prefix + "/"):
            raise InvalidFieldError(f"key {key!r} is not under bridge prefix {prefix!r}")
        key = key[len(prefix) + 1 :]
    return check_topic("/" + key)
