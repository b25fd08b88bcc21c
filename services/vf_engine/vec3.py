"""Small-vector helpers for the 200 Hz path, where numpy's general routines cost more
than the arithmetic (np.cross on (3,) arrays is ~10 µs through moveaxis)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Vec3 = NDArray[np.float64]


def cross3(a: Vec3, b: Vec3) -> Vec3:
    """a × b for two (3,) vectors."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(v: Vec3) -> float:
    """‖v‖ of a (3,) vector (np.linalg.norm's dispatch costs ~2 µs more)."""
    return float(np.sqrt(v @ v))
