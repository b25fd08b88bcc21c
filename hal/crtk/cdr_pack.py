"""The 1 kHz CRTK types packed straight into ROS 2 CDR bytes (JointState, WrenchStamped).

rosbags stays the reference for every message (and the only decoder): this module packs
the two types that the simulator and the services send every 1 kHz tick, where building
rosbags' message objects and walking its generic serializer cost ~18 % of the whole
in-process system's tick. The layout is plain XCDR1, little-endian, alignment counted
from the end of the 4-byte encapsulation header:

    JointState:    int32 sec, uint32 nanosec | string frame_id | sequence<string> name |
                   sequence<float64> position, velocity, effort
    WrenchStamped: int32 sec, uint32 nanosec | string frame_id | float64 force x y z,
                   torque x y z

(a string: uint32 length with the NUL, the UTF-8 bytes, NUL; a sequence: uint32 count,
then the elements, each aligned to its size). The tests check the bytes against rosbags
for random names, frames, stamps and values. Inputs are the checked ones of
:mod:`hal.crtk.codec`'s encoders: strings without NUL, finite float64 values.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Final

import numpy as np
from numpy.typing import NDArray

_ENCAPSULATION: Final = b"\x00\x01\x00\x00"  # CDR_LE, no options
_STAMP: Final = struct.Struct("<iI")
_U32: Final = struct.Struct("<I")
_SIX_F64: Final = struct.Struct("<6d")
_PAD: Final = tuple(b"\x00" * n for n in range(8))  # alignment padding of n bytes
_BLOCKS: dict[tuple[str, tuple[str, ...]], bytes] = {}  # (frame_id, names) → bytes
_BLOCKS_MAX: Final = 256


def _string(s: str, pos: int) -> tuple[bytes, int]:
    """A CDR string starting at (4-aligned) ``pos``, and the position after it."""
    raw = s.encode() + b"\x00"
    return _U32.pack(len(raw)) + raw, pos + 4 + len(raw)


def _frame_and_names(frame_id: str, names: tuple[str, ...]) -> bytes:
    """frame_id and the name sequence, from position 8 (after the stamp)."""
    key = (frame_id, names)
    block = _BLOCKS.get(key)
    if block is not None:
        return block
    out, pos = _string(frame_id, 8)
    parts = [out]
    pad = -pos % 4
    parts.append(_PAD[pad] + _U32.pack(len(names)))
    pos += pad + 4
    for name in names:
        pad = -pos % 4
        raw, pos = _string(name, pos + pad)
        parts.append(_PAD[pad] + raw)
    block = b"".join(parts)
    if len(_BLOCKS) < _BLOCKS_MAX:
        _BLOCKS[key] = block
    return block


def pack_joint_state(
    sec: int,
    nanosec: int,
    frame_id: str,
    names: tuple[str, ...],
    arrays: Sequence[NDArray[np.float64]],
) -> bytes:
    """CDR bytes of a JointState: stamp (``sec`` int32, ``nanosec`` uint32), ``frame_id``,
    ``names`` and the (position, velocity, effort) ``arrays``, each 1-D float64."""
    block = _frame_and_names(frame_id, names)
    parts = [_ENCAPSULATION, _STAMP.pack(sec, nanosec), block]
    pos = 8 + len(block)
    for a in arrays:
        n = a.shape[0]
        pad = -pos % 4
        parts.append(_PAD[pad] + _U32.pack(n))
        pos += pad + 4
        if n:
            pad = -pos % 8
            parts.append(_PAD[pad] + a.astype("<f8", copy=False).tobytes())
            pos += pad + 8 * n
    return b"".join(parts)


def pack_wrench_stamped(
    sec: int,
    nanosec: int,
    frame_id: str,
    force: tuple[float, float, float],
    torque: tuple[float, float, float],
) -> bytes:
    """CDR bytes of a WrenchStamped: stamp (``sec`` int32, ``nanosec`` uint32),
    ``frame_id``, ``force`` (3,) and ``torque`` (3,)."""
    frame, pos = _string(frame_id, 8)
    pad = -pos % 8
    return b"".join(
        (
            _ENCAPSULATION,
            _STAMP.pack(sec, nanosec),
            frame,
            _PAD[pad],
            _SIX_F64.pack(*force, *torque),
        )
    )
