"""The ROS 2 type store every CRTK encoder and decoder uses (rosbags, ROS 2 Jazzy).

Why Jazzy: it is the current ROS 2 LTS that dVRK 2.3+ and rmw_zenoh ship on, and rmw_zenoh
on Jazzy puts the RIHS01 type hash in every data key, which this store can compute
(:func:`type_hash_rihs01`). The CDR layout of every type used here is identical in the
Humble store (tests check it), so the bytes are the same for a Humble robot; only the
rmw_zenoh key differs (``TypeHashNotSupported``, see ``hal/dvrk/rmw_zenoh.py``).

``crtk_msgs`` is not in any rosbags store; it is registered from its ``.msg`` definition
(collaborative-robotics/crtk_msgs, ROS 2 branch).
"""

from __future__ import annotations

from typing import Any, Final

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

STORE: Final = Stores.ROS2_JAZZY

# Type names as the type store (and rmw_zenoh) spell them.
JOINT_STATE: Final = "sensor_msgs/msg/JointState"
POSE_STAMPED: Final = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED: Final = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED: Final = "geometry_msgs/msg/WrenchStamped"
JOY: Final = "sensor_msgs/msg/Joy"
OPERATING_STATE: Final = "crtk_msgs/msg/OperatingState"
EMPTY: Final = "std_msgs/msg/Empty"  # CRTK commands without arguments (hold, free)

CRTK_TYPES: Final = (
    JOINT_STATE,
    POSE_STAMPED,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    JOY,
    OPERATING_STATE,
    EMPTY,
)

# crtk_msgs/msg/OperatingState, field for field (standard states: DISABLED, ENABLED,
# PAUSED, FAULT).
OPERATING_STATE_MSG: Final = """\
std_msgs/Header header
string state
bool is_homed
bool is_busy
"""

# Longest sequence a decoder accepts; a garbage length prefix fails fast instead of
# making numpy allocate gigabytes. Generous for joint vectors, names and Joy arrays.
MAX_SEQUENCE_LENGTH: Final = 4096


def _build_typestore() -> Typestore:
    store = get_typestore(STORE)
    store.max_sequence_length = MAX_SEQUENCE_LENGTH
    store.register(get_types_from_msg(OPERATING_STATE_MSG, OPERATING_STATE))
    # rosbags generates and caches (de)serialiser code on a type's first use (~6 ms each):
    # do it at import, not as a deadline miss in the first 1 kHz tick.
    for typename in CRTK_TYPES:
        store.get_msgdef(typename)
    return store


TYPESTORE: Final[Typestore] = _build_typestore()

# Message classes (rosbags dataclasses generated at run time, hence Any for mypy); the
# codec constructs them positionally.
Time: Any = TYPESTORE.types["builtin_interfaces/msg/Time"]
Header: Any = TYPESTORE.types["std_msgs/msg/Header"]
Point: Any = TYPESTORE.types["geometry_msgs/msg/Point"]
Quaternion: Any = TYPESTORE.types["geometry_msgs/msg/Quaternion"]
Pose: Any = TYPESTORE.types["geometry_msgs/msg/Pose"]
Vector3: Any = TYPESTORE.types["geometry_msgs/msg/Vector3"]
Twist: Any = TYPESTORE.types["geometry_msgs/msg/Twist"]
Wrench: Any = TYPESTORE.types["geometry_msgs/msg/Wrench"]
JointState: Any = TYPESTORE.types[JOINT_STATE]
PoseStamped: Any = TYPESTORE.types[POSE_STAMPED]
TwistStamped: Any = TYPESTORE.types[TWIST_STAMPED]
WrenchStamped: Any = TYPESTORE.types[WRENCH_STAMPED]
Joy: Any = TYPESTORE.types[JOY]
OperatingState: Any = TYPESTORE.types[OPERATING_STATE]
Empty: Any = TYPESTORE.types[EMPTY]


def type_hash_rihs01(typename: str) -> str:
    """Return the ROS 2 (Iron+) type hash ``RIHS01_<64 hex>`` of ``typename``.

    Raises:
        KeyError: If the type is not in :data:`TYPESTORE`.
    """
    if typename not in TYPESTORE.fielddefs:
        valid = ", ".join(sorted(CRTK_TYPES))
        raise KeyError(f"unknown ROS 2 type {typename!r}; CRTK types: {valid}")
    return TYPESTORE.hash_rihs01(typename)
