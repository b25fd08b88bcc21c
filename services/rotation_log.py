"""log₃ of a relative rotation, compiled (numba), for the IK's Newton iterations.

``pinocchio.log3(R.T @ R_target)`` costs two numpy calls and a pinocchio call per
iteration, each 1–2.5 µs of dispatch and cold caches in the running system, for a few
dozen flops. Here the same angle-axis vector is computed inside the iteration's kernel.
Tested against ``pinocchio.log3`` near 0, at generic angles and near π
(``tests/test_rotation_log.py``).
"""

from __future__ import annotations

import math

from services.compiled import kernel

# Below this angle [rad], θ / (2 sin θ) by its series (1 + θ²/6) / 2: exact to ~1e-17.
_SMALL_RAD = 1e-4
# Above this angle [rad], the axis from the symmetric part of Rᵀ R_target: the skew part,
# 2 sin θ · axis, loses relative precision as sin θ falls (exp(log) off by 4e-15 at 2.9
# rad, 7e-14 at 3.13, 3e-10 within 1e-2 of π), while the symmetric part's stays at
# ~2e-15 from π/2 up; they cross near 2.2 rad.
_SYMMETRIC_ABOVE_RAD = 2.5


@kernel
def _dot_cols(A, B, i, j):  # type: ignore[no-untyped-def]
    """(Aᵀ B)[i, j] for (3, 3) matrices."""
    return A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@kernel
def relative_log3(R, R_target, out):  # type: ignore[no-untyped-def]
    """``out`` (3,) ← log₃(Rᵀ R_target) in [rad] (axis · angle, angle in [0, π]), for
    rotations ``R``, ``R_target`` (3, 3); returns the angle."""
    # E = Rᵀ R_target, entry by entry (scalars: no array to allocate).
    e00, e01, e02 = (
        _dot_cols(R, R_target, 0, 0),
        _dot_cols(R, R_target, 0, 1),
        _dot_cols(R, R_target, 0, 2),
    )
    e10, e11, e12 = (
        _dot_cols(R, R_target, 1, 0),
        _dot_cols(R, R_target, 1, 1),
        _dot_cols(R, R_target, 1, 2),
    )
    e20, e21, e22 = (
        _dot_cols(R, R_target, 2, 0),
        _dot_cols(R, R_target, 2, 1),
        _dot_cols(R, R_target, 2, 2),
    )
    vx = e21 - e12  # 2 sin θ · axis
    vy = e02 - e20
    vz = e10 - e01
    s2 = math.sqrt(vx * vx + vy * vy + vz * vz)  # 2 sin θ
    c2 = e00 + e11 + e22 - 1.0  # 2 cos θ
    theta = math.atan2(s2, c2)
    if theta < _SMALL_RAD:
        k = 0.5 + theta * theta / 12.0
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
    elif theta < _SYMMETRIC_ABOVE_RAD:
        k = theta / s2
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
    else:
        # (E + Eᵀ)/2 = cos θ I + (1 − cos θ) a aᵀ: the axis from its largest diagonal entry,
        # its sign from the skew part (which is 2 sin θ a, sin θ ≥ 0).
        c = 0.5 * c2
        w = 1.0 - c
        d0, d1, d2 = (e00 - c) / w, (e11 - c) / w, (e22 - c) / w
        if d0 >= d1 and d0 >= d2:
            a0 = math.sqrt(max(d0, 0.0))
            a1 = 0.5 * (e01 + e10) / w / a0
            a2 = 0.5 * (e02 + e20) / w / a0
        elif d1 >= d2:
            a1 = math.sqrt(max(d1, 0.0))
            a0 = 0.5 * (e01 + e10) / w / a1
            a2 = 0.5 * (e12 + e21) / w / a1
        else:
            a2 = math.sqrt(max(d2, 0.0))
            a0 = 0.5 * (e02 + e20) / w / a2
            a1 = 0.5 * (e12 + e21) / w / a2
        if a0 * vx + a1 * vy + a2 * vz < 0.0:
            a0, a1, a2 = -a0, -a1, -a2
        out[0], out[1], out[2] = theta * a0, theta * a1, theta * a2
    return theta
