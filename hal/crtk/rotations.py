"""Rotation matrix ↔ unit quaternion for the pose messages (``geometry_msgs/Pose``)."""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hal.crtk.checks import finite, readonly, vector
from hal.crtk.errors import InvalidFieldError

# |‖q‖ − 1| accepted on the wire (float32-origin quaternions are ~1e-7 off); then renormalised.
QUATERNION_NORM_TOLERANCE: Final = 1e-4
# max |RᵀR − I| and |det R − 1| accepted for a rotation matrix given to encode_pose.
ROTATION_TOLERANCE: Final = 1e-6


def quaternion_to_rotation(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a unit quaternion (4,) ``[x, y, z, w]``."""
    x, y, z, w = unit_quaternion(vector(q_xyzw, "quaternion_xyzw", 4)).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(rotation: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (4,) ``[x, y, z, w]`` with w ≥ 0 of a rotation matrix (3, 3)."""
    R = finite(rotation, "rotation")
    if R.shape != (3, 3):
        raise InvalidFieldError(f"rotation: expected shape (3, 3), got {R.shape}")
    # Plain floats from here: numpy's per-element scalar overhead dominated this 3 × 3
    # arithmetic (the operations, hence the result, are the same IEEE ones).
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    err = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(det - 1.0))
    if err > ROTATION_TOLERANCE:
        raise InvalidFieldError(
            f"rotation: not a rotation matrix (orthonormality/det error {err:.2e} > "
            f"{ROTATION_TOLERANCE:g})"
        )
    # Shepperd: take the largest of (trace, diagonal) to keep the square root well away from 0.
    tr = a + e + i
    candidates = (tr, a, e, i)
    k = candidates.index(max(candidates))  # the first largest, as argmax
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(h - f) / s, (c - g) / s, (d - b) / s, s / 4]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = [s / 4, (b + d) / s, (c + g) / s, (h - f) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 - a + e - i)
        q = [(b + d) / s, s / 4, (f + h) / s, (c - g) / s]
    else:
        s = 2.0 * math.sqrt(1.0 - a - e + i)
        q = [(c + g) / s, (f + h) / s, s / 4, (d - b) / s]
    qa = np.array(q)
    qa = -qa if qa[3] < 0 else qa
    return readonly(qa / np.linalg.norm(qa))


def unit_quaternion(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` (4,) normalised, if its norm is 1 within :data:`QUATERNION_NORM_TOLERANCE`."""
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidFieldError(
            f"quaternion {q.tolist()} has norm {norm:.6g}; valid: 1 ± {QUATERNION_NORM_TOLERANCE:g}"
        )
    return readonly(q / norm)
