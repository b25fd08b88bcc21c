"""A fixture as the master would render it: attraction point, projector, distance (SPEC §3.3).

The engine finds the nearest point in the slave frame, where the fixture lives, and
renders it in the master frame through the teleoperation map

    x_s = b_s + c R (x_m − b_m),    x_d = b_m + Rᵀ (Γ(s) − b_s) / c,    P_m = Rᵀ P_s R,

with R = R_sm, c the motion scale, b_m, b_s the anchors. This is the 200 Hz path of the
core, so it runs on plain floats: on (3,) and (3, 3) operands each numpy call costs more
(~0.5–1.5 µs) than the multiplications it does. Matrices are row-major 9-tuples.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from services.slave.teleop_map import TeleopMap
from services.vf_engine.fixture import Fixture
from services.vf_engine.nearest import NearestPoint

F3 = tuple[float, float, float]
F9 = tuple[float, float, float, float, float, float, float, float, float]  # row-major (3, 3)


class Candidate(NamedTuple):
    """One fixture (pose) the engine may command, seen from the master (a tuple: one is
    made at every tick, and it never leaves the engine).

    Attributes:
        fixture: The fixture, slave frame (a pose-stepped line is a new object).
        s: Curve parameter of the nearest point, in [0, 1].
        x_d_m: Attraction point (3,), master frame, in [m].
        projector: P_m onto the constrained axes, master frame, row-major (9,).
        rho_m: Constrained distance ‖P_m (x_d − x)‖ in master space, in [m].
        near: The nearest-point answer (slave frame) to warm-start the next query with;
            ``None`` for a line (closed form).
    """

    fixture: Fixture
    s: float
    x_d_m: F3
    projector: F9
    rho_m: float
    near: NearestPoint | None


def render_candidate(
    fixture: Fixture, x_m: F3, teleop: TeleopMap, near_prev: NearestPoint | None
) -> Candidate:
    """Nearest point of ``fixture`` to the handle at ``x_m`` (master frame, [m]), rendered
    in master space; ``near_prev`` warm-starts a curve's nearest-point search."""
    r, (bm0, bm1, bm2), (bs0, bs1, bs2), c = teleop.floats  # R_sm row-major
    x0, x1, x2 = x_m
    d0, d1, d2 = x0 - bm0, x1 - bm1, x2 - bm2
    x_s = (
        bs0 + c * (r[0] * d0 + r[1] * d1 + r[2] * d2),
        bs1 + c * (r[3] * d0 + r[4] * d1 + r[5] * d2),
        bs2 + c * (r[6] * d0 + r[7] * d1 + r[8] * d2),
    )
    s, (p0, p1, p2), near = fixture.geometry.closest_xyz(x_s, near_prev)
    q0, q1, q2 = p0 - bs0, p1 - bs1, p2 - bs2
    x_d = (
        bm0 + (r[0] * q0 + r[3] * q1 + r[6] * q2) / c,
        bm1 + (r[1] * q0 + r[4] * q1 + r[7] * q2) / c,
        bm2 + (r[2] * q0 + r[5] * q1 + r[8] * q2) / c,
    )
    (a0, a1, a2), complement = fixture.constrained_axis(s)
    # Rᵀ (a aᵀ) R = m mᵀ with m = Rᵀ a; and Rᵀ (I − a aᵀ) R = RᵀR − m mᵀ (R is a rotation
    # only to the map's tolerance, so RᵀR is formed rather than assumed to be I).
    m0 = r[0] * a0 + r[3] * a1 + r[6] * a2
    m1 = r[1] * a0 + r[4] * a1 + r[7] * a2
    m2 = r[2] * a0 + r[5] * a1 + r[8] * a2
    P: F9 = (m0 * m0, m0 * m1, m0 * m2, m1 * m0, m1 * m1, m1 * m2, m2 * m0, m2 * m1, m2 * m2)
    if complement:
        P = _gram_minus(r, P)
    e0, e1, e2 = x_d[0] - x0, x_d[1] - x1, x_d[2] - x2
    f0 = P[0] * e0 + P[1] * e1 + P[2] * e2
    f1 = P[3] * e0 + P[4] * e1 + P[5] * e2
    f2 = P[6] * e0 + P[7] * e1 + P[8] * e2
    rho = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    return Candidate(fixture, s, x_d, P, rho, near)


def _gram_minus(r: tuple[float, ...], mm: F9) -> F9:
    """RᵀR − M for R row-major ``r`` and M = m mᵀ row-major ``mm``."""
    g = [
        r[i] * r[j] + r[3 + i] * r[3 + j] + r[6 + i] * r[6 + j] - mm[3 * i + j]
        for i in range(3)
        for j in range(3)
    ]
    return (g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8])
