"""Local nearest point on a piecewise-cubic 3-D curve Γ(s) by Newton (SPEC §3.2).

Minimises g(s) = ½‖x − Γ(s)‖² by Newton on g'(s) = 0,

    s ← clamp(s − g'/g''),  g' = (Γ − x)·Γ',  g'' = Γ'·Γ' + (Γ − x)·Γ'',

with g'' := Γ'·Γ' where the curvature term makes it non-positive; the piece is looked up
again at every step, so iterates cross piece boundaries freely. This is the whole cost of
a tracking query, so it runs on scalar Python floats (one coefficient tuple per piece).
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Projection = tuple[float, float, float, float, float]
"""(s, Γ(s) as x, y, z in [m], distance ‖x − Γ(s)‖ in [m])."""

_NEWTON_MAX_IT = 40
_NEWTON_TOL_M = 1e-13  # |Δs|·|Γ'| below which Newton has converged (plus rounding level)


class NewtonProjection:
    """Newton's local minimiser of the distance, and Γ(s), on one piecewise cubic.

    Args:
        breaks: (P + 1,) increasing break points.
        coefs: (P, 4, 3) local power coefficients: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.
    """

    def __init__(self, breaks: FloatArray, coefs: FloatArray) -> None:
        n_p = coefs.shape[0]
        self._br: list[float] = breaks.tolist()
        self._last = n_p - 1
        speed = float(np.max(np.linalg.norm(coefs[:, 1], axis=1))) if n_p else 0.0
        self._tol2 = (_NEWTON_TOL_M + 1e-15 * speed) ** 2  # Δs is resolved to ~eps only
        a0, a1, a2, a3 = coefs[:, 0], coefs[:, 1], coefs[:, 2], coefs[:, 3]  # (P, 3) each
        # Per piece, per coordinate: a0, a1, a2, a3, 2a2, 3a3, 6a3 (for value, Γ', Γ'').
        per = np.stack([a0, a1, a2, a3, 2 * a2, 3 * a3, 6 * a3], axis=1)  # (P, 7, 3)
        self._cf: list[tuple[float, ...]] = [
            tuple(row) for row in np.transpose(per, (0, 2, 1)).reshape(n_p, 21).tolist()
        ]

    def solve(self, x0: float, x1: float, x2: float, s: float) -> Projection | None:
        """Local minimiser of g from s: (s, Γ(s), distance), or None if it failed."""
        br = self._br
        cf = self._cf
        last = self._last
        tol2 = self._tol2
        for _ in range(_NEWTON_MAX_IT):
            k = bisect_right(br, s) - 1
            k = 0 if k < 0 else (last if k > last else k)
            (ax, bx, cx, dx, ex, fx, gx, ay, by, cy, dy, ey, fy, gy, az, bz, cz, dz, ez, fz, gz) = (
                cf[k]
            )
            u = s - br[k]
            rx = ax + u * (bx + u * (cx + u * dx)) - x0
            ry = ay + u * (by + u * (cy + u * dy)) - x1
            rz = az + u * (bz + u * (cz + u * dz)) - x2
            vx = bx + u * (ex + u * fx)
            vy = by + u * (ey + u * fy)
            vz = bz + u * (ez + u * fz)
            vv = vx * vx + vy * vy + vz * vz
            if vv == 0.0:
                return None  # zero speed: Newton has no direction, let the global search decide
            gp = rx * vx + ry * vy + rz * vz
            gpp = vv + rx * (ex + u * gx) + ry * (ey + u * gy) + rz * (ez + u * gz)
            if gpp <= 0.0:
                gpp = vv
            s_new = s - gp / gpp
            s_new = 0.0 if s_new < 0.0 else (1.0 if s_new > 1.0 else s_new)
            ds = s_new - s
            if ds * ds * vv < tol2:
                # Converged: the remaining step is < 1e-13 m; return the point just evaluated.
                d = math.sqrt(rx * rx + ry * ry + rz * rz)
                return s, rx + x0, ry + x1, rz + x2, d
            s = s_new
        return None

    def point(self, s: float) -> tuple[float, float, float]:
        """Γ(s) in [m]."""
        k = min(max(bisect_right(self._br, s) - 1, 0), self._last)
        a = self._cf[k]
        u = s - self._br[k]
        return (
            a[0] + u * (a[1] + u * (a[2] + u * a[3])),
            a[7] + u * (a[8] + u * (a[9] + u * a[10])),
            a[14] + u * (a[15] + u * (a[16] + u * a[17])),
        )
