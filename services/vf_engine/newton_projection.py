"""Local nearest point on a piecewise-cubic 3-D curve Γ(s) by Newton (SPEC §3.2).

Minimises g(s) = ½‖x − Γ(s)‖² by Newton on g'(s) = 0,

    s ← clamp(s − g'/g''),  g' = (Γ − x)·Γ',  g'' = Γ'·Γ' + (Γ − x)·Γ'',

with g'' := Γ'·Γ' where the curvature term makes it non-positive; the piece is looked up
again at every step, so iterates cross piece boundaries freely. This is the whole cost of
a tracking query, so the iteration is compiled (numba, :func:`_newton`: 6.6 → ~1 µs per
query, a fifth of the engine's step); :meth:`NewtonProjection.point` stays on scalar
Python floats (one coefficient tuple per piece).
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
from numpy.typing import NDArray

from services.compiled import kernel, kernel_array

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
        flat = kernel_array(np.transpose(per, (0, 2, 1)).reshape(n_p, 21))  # (P, 21)
        self._cf: list[tuple[float, ...]] = [tuple(row) for row in flat.tolist()]
        self._br_array = kernel_array(breaks)  # (P + 1,); a curve's own may be read-only
        self._cf_array = flat  # the kernel's copy of the coefficients

    def solve(self, x0: float, x1: float, x2: float, s: float) -> Projection | None:
        """Local minimiser of g from s: (s, Γ(s), distance), or None if it failed."""
        if self._last < 0:
            return None
        # float(): an int would be another specialisation, compiled at this call.
        ok, s, p0, p1, p2, d = _newton(
            self._br_array, self._cf_array, self._tol2, float(x0), float(x1), float(x2), float(s)
        )
        return (s, p0, p1, p2, d) if ok else None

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


@kernel
def _newton(br, cf, tol2, x0, x1, x2, s):  # type: ignore[no-untyped-def]
    """:meth:`NewtonProjection.solve`, compiled: (converged, s, Γ(s) x, y, z, distance).

    ``br`` (P + 1,) break points, ``cf`` (P, 21) per piece and coordinate a0, a1, a2, a3,
    2a2, 3a3, 6a3; the arithmetic is that of the scalar form it replaced, step by step.
    """
    last = cf.shape[0] - 1
    for _ in range(_NEWTON_MAX_IT):
        k = np.searchsorted(br, s, side="right") - 1
        k = 0 if k < 0 else (last if k > last else k)
        c = cf[k]
        u = s - br[k]
        rx = c[0] + u * (c[1] + u * (c[2] + u * c[3])) - x0
        ry = c[7] + u * (c[8] + u * (c[9] + u * c[10])) - x1
        rz = c[14] + u * (c[15] + u * (c[16] + u * c[17])) - x2
        vx = c[1] + u * (c[4] + u * c[5])
        vy = c[8] + u * (c[11] + u * c[12])
        vz = c[15] + u * (c[18] + u * c[19])
        vv = vx * vx + vy * vy + vz * vz
        if vv == 0.0:
            break  # zero speed: Newton has no direction, let the global search decide
        gp = rx * vx + ry * vy + rz * vz
        gpp = vv + rx * (c[4] + u * c[6]) + ry * (c[11] + u * c[13]) + rz * (c[18] + u * c[20])
        if gpp <= 0.0:
            gpp = vv
        s_new = s - gp / gpp
        s_new = 0.0 if s_new < 0.0 else (1.0 if s_new > 1.0 else s_new)
        ds = s_new - s
        if ds * ds * vv < tol2:
            # Converged: the remaining step is < 1e-13 m; return the point just evaluated.
            return True, s, rx + x0, ry + x1, rz + x2, math.sqrt(rx * rx + ry * ry + rz * rz)
        s = s_new
    return False, s, 0.0, 0.0, 0.0, 0.0


def compile_kernels() -> None:
    """Compile (or load from the cache) :func:`_newton` now: a curve is fitted while the
    engine runs, and its first query must not wait for the compiler."""
    line = NewtonProjection(
        np.array([0.0, 1.0]), np.array([[[0.0] * 3, [1.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3]])
    )
    line.solve(0.5, 0.1, 0.0, 0.3)
