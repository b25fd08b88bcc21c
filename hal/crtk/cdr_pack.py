"""The CRTK types sent every tick packed straight into ROS 2 CDR bytes.

rosbags stays the reference for every message (and the only decoder): this module packs
the types that the simulator and the services send every tick (joint states, wrenches,
poses, twists), where building rosbags' message objects and walking its generic
serializer cost ~18 % of the whole in-process system's tick. The layout is plain XCDR1,
little-endian, alignment counted from the end of the 4-byte encapsulation header:

    JointState:    int32 sec, uint32 nanosec | string frame_id | sequence<string> name |
                   sequence<float64> position, velocity, effort
    WrenchStamped: int32 sec, uint32 nanosec | string frame_id | float64 force x y z,
                   torque x y z  (PoseStamped, TwistStamped: the same, 7 and 6 float64)

(a string: uint32 length with the NUL, the UTF-8 bytes, NUL; a sequence: uint32 count,
then the elements, each aligned to its size). A JointState of one frame, name list and
set of lengths packs with one ``struct`` format, remembered; the values an in-process
decoder gets back (:mod:`hal.crtk.recent`) are read-only views into the very bytes. The
tests check the bytes against rosbags for random names, frames, stamps and values.
Inputs are the checked ones of :mod:`hal.crtk.codec`'s encoders: strings without NUL,
finite float64 values.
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
_PAD: Final = tuple(b"\x00" * n for n in range(8))  # alignment padding of n bytes
_BLOCKS: dict[tuple[str, tuple[str, ...]], bytes] = {}  # (frame_id, names) → bytes
_BLOCKS_MAX: Final = 256
_HEADS: dict[str, bytes] = {}  # frame_id → its CDR string, padded to 8
_DOUBLES: dict[int, struct.Struct] = {}  # count → the struct of that many float64
_LAYOUTS: dict[tuple[str, tuple[str, ...], tuple[int, ...]], JointStateLayout] = {}
_F8: Final = np.dtype("<f8")
_EMPTY: Final = np.zeros(0)
_EMPTY.flags.writeable = False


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


class JointStateLayout:
    """The CDR layout of a JointState with one ``frame_id``, ``names`` and array lengths:
    one ``struct`` format for the whole message, and where each array's values sit."""

    def __init__(self, frame_id: str, names: tuple[str, ...], lengths: tuple[int, ...]):
        block = _frame_and_names(frame_id, names)
        fmt, pos = [f"<4siI{len(block)}s"], 8 + len(block)
        self.offsets: list[tuple[int, int]] = []  # (byte offset in the payload, length)
        for n in lengths:
            pad = -pos % 4
            fmt.append(f"{pad}xI")
            pos += pad + 4
            if n:
                pad = -pos % 8
                fmt.append(f"{pad}x{n}d")
                pos += pad
                self.offsets.append((4 + pos, n))  # after the 4-byte encapsulation
                pos += 8 * n
            else:
                self.offsets.append((0, 0))
        self._struct = struct.Struct("".join(fmt))
        self._head = (_ENCAPSULATION, block)
        # The arrays are views of one float64 span (every offset is 4 mod 8, so they fall
        # on its grid, separated by the count and padding between them): one frombuffer
        # per payload, then three slices.
        used = [(o, n) for o, n in self.offsets if n]
        self._span = (
            (used[0][0], (used[-1][0] + 8 * used[-1][1] - used[0][0]) // 8) if used else None
        )
        self._slices = tuple(
            slice((o - used[0][0]) // 8, (o - used[0][0]) // 8 + n) if n else None
            for o, n in self.offsets
        )

    def pack(self, sec: int, nanosec: int, values: Sequence[Sequence[float]]) -> bytes:
        """CDR bytes for stamp (``sec`` int32, ``nanosec`` uint32) and the (position,
        velocity, effort) ``values`` (floats, of this layout's lengths)."""
        p, v, e = values
        encapsulation, block = self._head
        return self._struct.pack(
            encapsulation, sec, nanosec, block, len(p), *p, len(v), *v, len(e), *e
        )

    def arrays(self, payload: bytes) -> tuple[NDArray[np.float64], ...]:
        """The (position, velocity, effort) of ``payload`` (packed with this layout) as
        read-only views into it (bytes are immutable: nothing can change them), each
        little-endian and 4 bytes off 8-byte alignment, as CDR places them."""
        if self._span is None:
            return _EMPTY, _EMPTY, _EMPTY
        offset, count = self._span
        span = np.frombuffer(payload, _F8, count, offset)
        p, v, e = self._slices  # (unrolled: a generator costs ~3 µs a call in the loop)
        return (
            _EMPTY if p is None else span[p],
            _EMPTY if v is None else span[v],
            _EMPTY if e is None else span[e],
        )


def joint_state_layout(
    frame_id: str, names: tuple[str, ...], lengths: tuple[int, ...]
) -> JointStateLayout:
    """The (remembered) layout of JointStates with these ``frame_id``, ``names`` and
    array ``lengths``."""
    key = (frame_id, names, lengths)
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = JointStateLayout(frame_id, names, lengths)
        if len(_LAYOUTS) < _BLOCKS_MAX:
            _LAYOUTS[key] = layout
    return layout


def pack_stamped_doubles(sec: int, nanosec: int, frame_id: str, values: Sequence[float]) -> bytes:
    """CDR bytes of a stamped message whose body is float64s only: a ``std_msgs/Header``
    (stamp ``sec`` int32, ``nanosec`` uint32, ``frame_id``) and then ``values`` in order
    (WrenchStamped: force, torque; PoseStamped: position, quaternion xyzw; TwistStamped:
    linear, angular)."""
    head = _HEADS.get(frame_id)
    if head is None:
        frame, pos = _string(frame_id, 8)
        head = frame + _PAD[-pos % 8]
        if len(_HEADS) < _BLOCKS_MAX:
            _HEADS[frame_id] = head
    doubles = _DOUBLES.get(len(values))
    if doubles is None:
        doubles = _DOUBLES[len(values)] = struct.Struct(f"<{len(values)}d")
    return b"".join((_ENCAPSULATION, _STAMP.pack(sec, nanosec), head, doubles.pack(*values)))


def pack_wrench_stamped(
    sec: int,
    nanosec: int,
    frame_id: str,
    force: tuple[float, float, float],
    torque: tuple[float, float, float],
) -> bytes:
    """CDR bytes of a WrenchStamped: stamp (``sec`` int32, ``nanosec`` uint32),
    ``frame_id``, ``force`` (3,) and ``torque`` (3,)."""
    return pack_stamped_doubles(sec, nanosec, frame_id, (*force, *torque))


def wrench_arrays(payload: bytes) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(force (3,), torque (3,)) of a packed WrenchStamped, as read-only views into it
    (its last 48 bytes; little-endian, 4 bytes off 8-byte alignment)."""
    end = len(payload)
    return np.frombuffer(payload, _F8, 3, end - 48), np.frombuffer(payload, _F8, 3, end - 24)
