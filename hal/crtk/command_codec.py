"""CRTK commands without arguments (``hold``, ``free``): ``std_msgs/Empty`` as ROS 2 CDR.

The dVRK takes ``<arm>/hold`` as a ``std_msgs/msg/Empty``: the arm stops where it is and
holds that position until it is given a servo command again.
"""

from __future__ import annotations

from hal.crtk import types as t
from hal.crtk.codec import Bytes, _deserialize, _serialize

_EMPTY_CDR = _serialize(t.Empty(0), t.EMPTY)  # b"\x00\x01\x00\x00\x00": header + one byte


def encode_hold() -> bytes:
    """A CRTK ``hold`` command (``std_msgs/Empty``)."""
    return _EMPTY_CDR


def decode_hold(data: Bytes) -> bool:
    """Check that ``data`` is a ``std_msgs/Empty`` (raises MalformedMessageError); True."""
    _deserialize(data, t.EMPTY)
    return True
