"""Field checks shared by the CRTK encoders and decoders (:mod:`hal.crtk.codec`).

Every check raises a typed :mod:`hal.crtk.errors` error saying what was wrong. The hot
paths (joint states and wrenches, several per 1 kHz tick in every service) first try a
fast test that accepts exactly the values the full checks accept, and run the full checks
only when it fails, so that a rejection reads the same either way:

- finiteness: a sum of finite floats is finite unless it overflows, so a finite sum
  proves every term finite; only a non-finite sum needs the element-wise test;
- string sequences (joint names, frame ids) repeat every tick: a tuple once checked is
  remembered (bounded), and later equal tuples skip the per-string checks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hal.crtk import types as t
from hal.crtk.errors import InvalidFieldError, NonFiniteError

F64: Final = np.dtype(np.float64)
_INT32: Final = np.iinfo(np.int32)
_CHECKED_STRINGS: dict[tuple[str, ...], None] = {}
_CHECKED_STRINGS_MAX: Final = 256  # distinct name lists remembered (joint names, frames)


def readonly(arr: NDArray[Any]) -> NDArray[Any]:
    """Freeze an array this package owns (never one a caller passed in)."""
    arr.flags.writeable = False
    return arr


def finite(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """A float64 copy of ``value``, all finite."""
    try:
        # Always a copy: the result is made read-only and must never be the caller's array.
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidFieldError(f"{name}: expected numbers, got {value!r}") from exc
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name}: {arr.tolist()} contains NaN or inf; all must be finite")
    return arr


def vector(value: ArrayLike, name: str, length: int | None = None) -> NDArray[np.float64]:
    """A read-only finite float64 copy of ``value``, 1-D (of ``length`` if given)."""
    arr = finite(value, name)
    if arr.ndim != 1 or (length is not None and arr.shape[0] != length):
        want = f"({length},)" if length is not None else "(n,)"
        raise InvalidFieldError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.shape[0] > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(f"{name}: {arr.shape[0]} entries; valid: ≤ {t.MAX_SEQUENCE_LENGTH}")
    return readonly(arr)


def finite_floats(arrays: Sequence[NDArray[np.float64]]) -> list[list[float]] | None:
    """The entries of the 1-D ``arrays`` as floats, only if every one is finite (None may
    also be an overflow of their sum)."""
    lists = [a.tolist() for a in arrays]
    total = 0.0
    for floats in lists:
        total += sum(floats)
    return lists if math.isfinite(total) else None


def vectors_to_send(
    values: Sequence[ArrayLike],
) -> tuple[list[NDArray[np.float64]], list[list[float]]] | None:
    """Encoder fast path: ``values`` as 1-D contiguous float64 arrays (not copied: the
    encoder only reads them) with their entries as floats, if each is one and all are
    finite; else None (then :func:`vector` on each says what is wrong)."""
    arrays = []
    for v in values:
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if a.ndim != 1 or not a.flags.c_contiguous or a.shape[0] > t.MAX_SEQUENCE_LENGTH:
            return None
        arrays.append(a)
    lists = finite_floats(arrays)
    return None if lists is None else (arrays, lists)


def received_vectors(values: Sequence[Any]) -> list[NDArray[np.float64]] | None:
    """Decoder fast path: rosbags' float64 sequences kept as they are (no copy) if each is
    a read-only 1-D float64 array (a view into the immutable payload copy) and all are
    finite; else None (then :func:`vector` copies and checks each)."""
    for a in values:
        if type(a) is not np.ndarray or a.dtype is not F64 or a.ndim != 1 or a.flags.writeable:
            return None
    return list(values) if finite_floats(values) is not None else None


def xyz(value: ArrayLike, name: str) -> tuple[float, float, float]:
    """A finite 3-vector as three floats (position, force, velocity)."""
    if type(value) is np.ndarray and value.dtype is F64 and value.shape == (3,):
        x, y, z = value.tolist()
        if math.isfinite(x + y + z):
            return x, y, z
    x, y, z = vector(value, name, 3).tolist()
    return x, y, z


def received_xyz(x: float, y: float, z: float, name: str) -> NDArray[np.float64]:
    """A decoded 3-vector (floats from rosbags) as a read-only array, all finite."""
    if math.isfinite(x + y + z):
        return readonly(np.array((x, y, z)))
    return vector((x, y, z), name, 3)


def strings(values: Sequence[str], name: str) -> tuple[str, ...]:
    """A tuple of strings without NUL, at most ``MAX_SEQUENCE_LENGTH`` of them."""
    if isinstance(values, str):
        raise InvalidFieldError(
            f"{name}: expected a sequence of strings, got the string {values!r}"
        )
    out = tuple(values)
    try:
        if out in _CHECKED_STRINGS:
            return out  # only all-string tuples are remembered, and only strings equal them
    except TypeError:
        pass  # unhashable entries are no strings: the checks below say so
    if len(out) > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(f"{name}: {len(out)} entries; valid: ≤ {t.MAX_SEQUENCE_LENGTH}")
    for s in out:
        if not isinstance(s, str) or "\x00" in s:
            raise InvalidFieldError(f"{name}: {s!r} is not a string without NUL characters")
    if len(_CHECKED_STRINGS) < _CHECKED_STRINGS_MAX:
        _CHECKED_STRINGS[out] = None
    return out


def int32_vector(value: ArrayLike, name: str) -> NDArray[np.int32]:
    """A 1-D int32 array of ``value`` (integers within int32)."""
    try:
        arr = np.array(value)
    except (TypeError, ValueError) as exc:
        raise InvalidFieldError(f"{name}: expected integers, got {value!r}") from exc
    if arr.size == 0:
        return np.zeros(0, dtype=np.int32)
    if arr.ndim != 1 or arr.dtype.kind not in "biu" or arr.shape[0] > t.MAX_SEQUENCE_LENGTH:
        raise InvalidFieldError(
            f"{name}: {value!r}; valid: a 1-D sequence of ≤ {t.MAX_SEQUENCE_LENGTH} integers"
        )
    if arr.min() < _INT32.min or arr.max() > _INT32.max:
        raise InvalidFieldError(f"{name}: {arr.tolist()}; valid: int32 values")
    return arr.astype(np.int32)


def check_joint_lengths(n_names: int, arrays: Sequence[NDArray[np.float64]]) -> None:
    """Each non-empty array has one length, that of the names when there are names."""
    n = n_names
    for a in arrays:
        m = len(a)
        if m and not n:
            n = m
        if m and m != n:
            got = ", ".join(
                f"{k}={len(b)}"
                for k, b in zip(("position", "velocity", "effort"), arrays, strict=True)
            )
            raise InvalidFieldError(
                f"JointState: names={n_names}, {got}; each non-empty array must have one "
                "length (that of names when names are given)"
            )
