"""Rotation helpers on SO(3): exponential map, pose error (16) and its tracking (17)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.vec3 import cross3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]


def hat(w: Vec3) -> Mat3:
    """Skew-symmetric matrix of ``w`` (3,), so that ``hat(w) @ v == cross(w, v)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(w: Vec3) -> Mat3:
    """Rotation matrix exp(hat(w)) by Rodrigues' formula; ``w`` (3,) is an axis-angle in [rad]."""
    theta = float(np.linalg.norm(w))
    W = hat(w)
    if theta < 1e-9:
        # Second-order series keeps the result orthogonal to ~1e-18 at tiny angles.
        return np.eye(3) + W + 0.5 * (W @ W)
    return np.eye(3) + (np.sin(theta) / theta) * W + ((1.0 - np.cos(theta)) / theta**2) * (W @ W)


def orientation_error(R: Mat3, R_d: Mat3) -> Vec3:
    """Orientation error e_O = ½(n × n_d + s × s_d + a × a_d) of eq. (16), in the world frame.

    Args:
        R: Current fixture rotation (3, 3), columns n, s, a in the world frame.
        R_d: Desired fixture rotation (3, 3), same convention.
    """
    return 0.5 * (
        cross3(R[:, 0], R_d[:, 0]) + cross3(R[:, 1], R_d[:, 1]) + cross3(R[:, 2], R_d[:, 2])
    )


def track_pose(
    origin_m: Vec3,
    R: Mat3,
    origin_d_m: Vec3,
    R_d: Mat3,
    gain_position_per_s: float,
    gain_orientation_per_s: float,
    dt_s: float,
) -> tuple[Vec3, Mat3]:
    """One step of the first-order pose tracking ė + Λ e = 0 of eq. (17).

    The position is integrated exactly (exponential decay of e_P over ``dt_s``); the
    orientation is integrated on SO(3) by the exponential map of ω = Λ_o e_O, never by
    adding to matrix entries, so ``R`` stays a rotation.

    Args:
        origin_m: Current fixture origin O_vf (3,) in [m].
        R: Current fixture rotation (3, 3).
        origin_d_m: Desired origin O_vf,d (3,) in [m].
        R_d: Desired rotation (3, 3).
        gain_position_per_s: Λ_p in [1/s].
        gain_orientation_per_s: Λ_o in [1/s].
        dt_s: Step in [s].

    Returns:
        The new (origin (3,), rotation (3, 3)).
    """
    decay = 1.0 - np.exp(-gain_position_per_s * dt_s)
    origin_new = origin_m + decay * (origin_d_m - origin_m)
    omega = gain_orientation_per_s * orientation_error(R, R_d)  # (3,) world-frame rate
    R_new = exp_so3(omega * dt_s) @ R
    return origin_new, orthonormalize(R_new)


def orthonormalize(R: Mat3) -> Mat3:
    """Gram–Schmidt on the columns of ``R`` (3, 3), against round-off accumulated over
    many steps; for a matrix already orthonormal to ~1e-15 this changes it by as much."""
    x = R[:, 0] / np.linalg.norm(R[:, 0])
    y = R[:, 1] - (x @ R[:, 1]) * x
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, cross3(x, y)])
