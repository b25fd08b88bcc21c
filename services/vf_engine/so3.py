"""Rotation helpers on SO(3): exponential map, pose error (16) and its tracking (17).

The arithmetic runs on tuples of floats (``*_xyz`` functions; a (3, 3) matrix is a
row-major 9-tuple), compiled: the pose is stepped at every 200 Hz pose-mode tick, where
each numpy call on (3,) and (3, 3) operands costs more than the few multiplications it
does, and the same arithmetic as interpreted Python cost 3 µs of the engine's 30 µs
step. The kernels take tuples of floats only (a list, or an int inside a tuple, would be
compiled again, inside the loop); the array functions wrap them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from services.compiled import kernel

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
F3 = tuple[float, float, float]
F9 = tuple[float, float, float, float, float, float, float, float, float]  # row-major (3, 3)


def hat(w: Vec3) -> Mat3:
    """Skew-symmetric matrix of ``w`` (3,), so that ``hat(w) @ v == cross(w, v)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_so3(w: Vec3) -> Mat3:
    """Rotation matrix exp(hat(w)) by Rodrigues' formula; ``w`` (3,) is an axis-angle in [rad]."""
    w0, w1, w2 = np.asarray(w, dtype=np.float64).reshape(3).tolist()
    return np.array(exp_so3_xyz(w0, w1, w2)).reshape(3, 3)


@kernel
def exp_so3_xyz(w0: float, w1: float, w2: float) -> F9:
    """exp(hat(w)) = I + (sin θ / θ) W + ((1 − cos θ) / θ²) W², θ = ‖w‖, row-major."""
    theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if theta < 1e-9:
        # Second-order series keeps the result orthogonal to ~1e-18 at tiny angles.
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    # W² = w wᵀ − θ² I, entry by entry as hat(w) @ hat(w) forms it.
    q01, q02, q12 = w0 * w1, w0 * w2, w1 * w2
    return (
        1.0 + b * (-(w2 * w2) - w1 * w1),
        -(a * w2) + b * q01,
        a * w1 + b * q02,
        a * w2 + b * q01,
        1.0 + b * (-(w2 * w2) - w0 * w0),
        -(a * w0) + b * q12,
        -(a * w1) + b * q02,
        a * w0 + b * q12,
        1.0 + b * (-(w1 * w1) - w0 * w0),
    )


def orientation_error(R: Mat3, R_d: Mat3) -> Vec3:
    """Orientation error e_O = ½(n × n_d + s × s_d + a × a_d) of eq. (16), in the world frame.

    Args:
        R: Current fixture rotation (3, 3), columns n, s, a in the world frame.
        R_d: Desired fixture rotation (3, 3), same convention.
    """
    return np.array(orientation_error_xyz(tuple_f9(R), tuple_f9(R_d)))


@kernel
def orientation_error_xyz(r: F9, d: F9) -> F3:
    """e_O of eq. (16) for row-major rotations ``r`` and ``d`` (column j = r[j], r[3+j], r[6+j])."""
    n0, s0, a0, n1, s1, a1, n2, s2, a2 = r
    m0, t0, b0, m1, t1, b1, m2, t2, b2 = d  # n_d, s_d, a_d
    return (
        0.5 * ((n1 * m2 - n2 * m1) + (s1 * t2 - s2 * t1) + (a1 * b2 - a2 * b1)),
        0.5 * ((n2 * m0 - n0 * m2) + (s2 * t0 - s0 * t2) + (a2 * b0 - a0 * b2)),
        0.5 * ((n0 * m1 - n1 * m0) + (s0 * t1 - s1 * t0) + (a0 * b1 - a1 * b0)),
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
    o, r = track_pose_xyz(
        tuple_f3(origin_m),
        tuple_f9(R),
        tuple_f3(origin_d_m),
        tuple_f9(R_d),
        float(gain_position_per_s),
        float(gain_orientation_per_s),
        float(dt_s),
    )
    return np.array(o), np.array(r).reshape(3, 3)


@kernel
def track_pose_xyz(
    o: F3,
    r: F9,
    o_d: F3,
    r_d: F9,
    gain_position_per_s: float,
    gain_orientation_per_s: float,
    dt_s: float,
) -> tuple[F3, F9]:
    """:func:`track_pose` on floats: origins (3,) in [m], rotations row-major (9,).

    A step that would not be finite (a non-finite target or gain) is not taken: the pose
    comes back unchanged. Taken, it would be the line the next step starts from, and a
    pose-mode fixture would stay without force until the mode changed.
    """
    decay = 1.0 - math.exp(-gain_position_per_s * dt_s)
    origin = (
        o[0] + decay * (o_d[0] - o[0]),
        o[1] + decay * (o_d[1] - o[1]),
        o[2] + decay * (o_d[2] - o[2]),
    )
    e0, e1, e2 = orientation_error_xyz(r, r_d)
    g = gain_orientation_per_s
    E = exp_so3_xyz(g * e0 * dt_s, g * e1 * dt_s, g * e2 * dt_s)  # ω dt, ω = Λ_o e_O
    # E @ R, then Gram–Schmidt against the round-off that many steps accumulate.
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = E
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    m = (
        e00 * r00 + e01 * r10 + e02 * r20,
        e00 * r01 + e01 * r11 + e02 * r21,
        e00 * r02 + e01 * r12 + e02 * r22,
        e10 * r00 + e11 * r10 + e12 * r20,
        e10 * r01 + e11 * r11 + e12 * r21,
        e10 * r02 + e11 * r12 + e12 * r22,
        e20 * r00 + e21 * r10 + e22 * r20,
        e20 * r01 + e21 * r11 + e22 * r21,
        e20 * r02 + e21 * r12 + e22 * r22,
    )
    out = orthonormalize_xyz(m)
    # One NaN anywhere reaches the diagonal through the normalisations.
    if not math.isfinite(origin[0] + origin[1] + origin[2] + out[0] + out[4] + out[8]):
        return (o[0], o[1], o[2]), r
    return origin, out


def orthonormalize(R: Mat3) -> Mat3:
    """Gram–Schmidt on the columns of ``R`` (3, 3), against round-off accumulated over
    many steps; for a matrix already orthonormal to ~1e-15 this changes it by as much."""
    return np.array(orthonormalize_xyz(tuple_f9(R))).reshape(3, 3)


@kernel
def orthonormalize_xyz(r: F9) -> F9:
    """:func:`orthonormalize` on a row-major 9-tuple: columns x, y ⟂ x, z = x × y."""
    x0, x1, x2 = r[0], r[3], r[6]
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    n = n if n > 0.0 else math.nan  # a zero column gives NaN, as numpy's 0/0 does
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    c0, c1, c2 = r[1], r[4], r[7]
    p = x0 * c0 + x1 * c1 + x2 * c2
    y0, y1, y2 = c0 - p * x0, c1 - p * x1, c2 - p * x2
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    n = n if n > 0.0 else math.nan
    y0, y1, y2 = y0 / n, y1 / n, y2 / n
    z0, z1, z2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
    return (x0, y0, z0, x1, y1, z1, x2, y2, z2)


def tuple_f3(v: Vec3) -> F3:
    """``v`` (3,) as a tuple of three floats, the kernels' vector type."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3).tolist()
    return (x, y, z)


def tuple_f9(m: Mat3) -> F9:
    """``m`` (3, 3) as a row-major tuple of nine floats, the kernels' matrix type."""
    return tuple(np.asarray(m, dtype=np.float64).reshape(9).tolist())  # type: ignore[return-value]


def compile_kernels() -> None:
    """Compile (or load from the cache) the pose kernels now, for the tuples of floats
    the engine passes: the first pose-mode tick must not wait for the compiler."""
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    track_pose_xyz((0.0, 0.0, 0.0), eye, (0.0, 0.0, 0.0), eye, 1.0, 1.0, 0.005)
    # Called from Python by the array functions too: a kernel compiled into another is
    # not compiled for calls from Python.
    exp_so3_xyz(0.0, 0.0, 0.0)
    orientation_error_xyz(eye, eye)
    orthonormalize_xyz(eye)
