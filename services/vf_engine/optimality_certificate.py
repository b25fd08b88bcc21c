"""Certificate that a nearest point on a piecewise-cubic curve is the global one (SPEC §3.2).

A local minimum s̄ at distance d from the query x is *certified* global when:

* every sub-interval J of the curve (each piece split in a few parts) has a box that
  contains Γ(J) (the box of its Bernstein control points); if the box is farther from x
  than d, J cannot hold a closer point;
* the remaining sub-intervals form one run containing s̄ on which g is provably convex:
  g'' ≥ min|Γ'|² − max (x − Γ)·Γ'' > 0 (interval bounds over the box), so s̄ is the only
  minimum there.

A :class:`Certificate` stays valid for nearby queries: it is re-used while the query moved
less than its slack (the distance margins above shrink by at most the motion).

Assumes Γ is C¹ (true for the fitted curves, which are C²): convexity on a window that
spans piece boundaries relies on g' being continuous.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

TOL_DISTANCE_M = 1e-10
"""Two distances closer than this count as equal when excluding parts of the curve."""
CERT_MARGIN_M = 2e-3
"""Extra reach of a certificate's window: it is re-used while the query moves ~1 mm."""
_TARGET_SUBINTERVALS = 256
_ONES3 = np.ones(3)
_SMALL_WINDOW = 6  # windows of fewer sub-intervals are checked in scalar Python


@dataclass(frozen=True, slots=True)
class Certificate:
    """Why an answer is the global minimum, re-usable for nearby queries.

    Attributes:
        owner: The solver (curve) it belongs to; ignored for any other.
        x: (3,) query point it was established at, as a tuple, in [m].
        clearance_m: Lower bound of the distance from ``x`` to the curve outside the
            window.
        slack_m: g stays convex on the window while the query moves less than this.
        s_lo, s_hi: The window in s.
    """

    owner: object
    x: tuple[float, float, float]
    clearance_m: float
    slack_m: float
    s_lo: float
    s_hi: float


class SubintervalBounds:
    """Boxes of Γ and bounds of Γ', Γ'' on every sub-interval of one piecewise cubic.

    Args:
        breaks: (P + 1,) increasing break points, breaks[0] = 0, breaks[-1] = 1.
        coefs: (P, 4, 3) local power coefficients: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.

    Attributes:
        sub_piece: (J,) piece index of each sub-interval.
        knots_T: (3, J + 1) Γ at the sub-interval ends.
        knot_s: The J + 1 sub-interval ends in s.
    """

    def __init__(self, breaks: FloatArray, coefs: FloatArray) -> None:
        b, c = breaks, coefs
        n_p = c.shape[0]
        n_sub = max(1, min(4, _TARGET_SUBINTERVALS // n_p))
        h = np.diff(b)  # (P,)
        frac = np.arange(n_sub) / n_sub
        piece = np.repeat(np.arange(n_p), n_sub)  # (J,)
        u0 = (h[:, None] * frac[None, :]).reshape(-1)  # (J,) local start
        ln = np.repeat(h / n_sub, n_sub)  # (J,) length in s
        a0, a1, a2, a3 = (c[piece, j] for j in range(4))  # (J, 3)
        uu = u0[:, None]
        lv = ln[:, None]
        p0 = a0 + uu * (a1 + uu * (a2 + uu * a3))  # Taylor coefficients at u0
        p1 = (a1 + uu * (2 * a2 + uu * 3 * a3)) * lv
        p2 = (a2 + uu * 3 * a3) * lv**2
        p3 = a3 * lv**3
        bern = np.stack([p0, p0 + p1 / 3, p0 + (2 * p1 + p2) / 3, p0 + p1 + p2 + p3])  # (4,J,3)
        lo = bern.min(axis=0)
        hi = bern.max(axis=0)
        # (3, J) layout: numpy broadcasts a (3, 1) query much faster over contiguous rows.
        self._loT = np.ascontiguousarray(lo.T)
        self._hiT = np.ascontiguousarray(hi.T)
        # Γ'' is linear on a piece: its box and max norm over J come from the two ends.
        w_start = 2 * a2 + 6 * a3 * uu
        w_end = 2 * a2 + 6 * a3 * (uu + lv)
        wc = 0.5 * (w_start + w_end)
        wr = 0.5 * np.abs(w_end - w_start)
        self._wcT = np.ascontiguousarray(wc.T)
        self._wrT = np.ascontiguousarray(wr.T)
        self._midT = np.ascontiguousarray((0.5 * (lo + hi)).T)
        amax = np.maximum(np.linalg.norm(w_start, axis=1), np.linalg.norm(w_end, axis=1))
        umid = uu + 0.5 * lv
        v_mid = np.linalg.norm(a1 + umid * (2 * a2 + umid * 3 * a3), axis=1)
        vmin = np.maximum(v_mid - amax * 0.5 * ln, 0.0)
        half = 0.5 * (hi - lo)
        # max over the boxes of Σ|r_i − rc_i|·|w_i|: the rc-independent part of the bound.
        const = np.einsum("ij,ij->i", half, np.abs(wc) + wr)
        self._vmin2_minus = vmin * vmin * (1.0 - 1e-12) - const * (1.0 + 1e-12)
        with np.errstate(divide="ignore"):
            self._inv_amax = np.where(amax > 0.0, 1.0 / (amax * (1.0 + 1e-12)), np.inf)
        win = np.column_stack(
            [self._midT.T, wc, wr, self._vmin2_minus, np.minimum(self._inv_amax, 1e300)]
        )
        self._win: list[tuple[float, ...]] = [tuple(r) for r in win.tolist()]
        s_start = b[piece] + u0
        self._sub_starts: list[float] = s_start.tolist()
        self._sub_ends: list[float] = [*s_start[1:].tolist(), float(b[-1])]
        self._n_sub_total = int(piece.shape[0])
        self.sub_piece = piece
        knots = np.append(p0, (p0[-1] + p1[-1] + p2[-1] + p3[-1])[None], axis=0)  # (J+1, 3)
        self.knots_T = np.ascontiguousarray(knots.T)
        self.knot_s: list[float] = [*s_start.tolist(), float(b[-1])]

    def certify(
        self, owner: object, x0: float, x1: float, x2: float, s: float, d: float
    ) -> Certificate | None:
        """Certificate that s (distance d) is the global minimum for x, or None.

        First with a window reaching ``CERT_MARGIN_M`` (+ d/4) beyond d, so the certificate
        stays valid while the query moves by about half that; then with the tightest one.
        """
        x = np.array(((x0,), (x1,), (x2,)))  # (3, 1)
        lb2 = self.box_dist2(x)
        j = min(max(bisect_right(self._sub_starts, s) - 1, 0), self._n_sub_total - 1)
        wide = d + CERT_MARGIN_M + 0.25 * d
        cert = self._window_certificate(owner, x, lb2, j, s, wide * wide)
        if cert is None:
            tight = d - TOL_DISTANCE_M
            thr2 = tight * tight if tight > 0.0 else 0.0
            cert = self._window_certificate(owner, x, lb2, j, s, thr2)
        return cert

    def box_dist2(self, x: FloatArray) -> FloatArray:
        """(J,) squared distance from x (3, 1) to every sub-interval box."""
        e = np.maximum(self._loT - x, x - self._hiT)
        np.maximum(e, 0.0, out=e)
        e *= e
        return _ONES3 @ e

    def _window_certificate(
        self, owner: object, x: FloatArray, lb2: FloatArray, j: int, s: float, thr2: float
    ) -> Certificate | None:
        """Window = sub-intervals with box distance² < thr2 plus s's own (index j)."""
        idx = np.flatnonzero(lb2 < thr2)
        if idx.size:
            i0, i1 = min(int(idx[0]), j), max(int(idx[-1]), j)
            extra = 0 if lb2[j] < thr2 else 1
            if i1 - i0 + 1 != idx.size + extra:
                return None  # another part of the curve comes close: not local
        else:
            i0 = i1 = j
        # Include a neighbour when s sits on a sub-interval boundary.
        if i0 > 0 and s - self._sub_starts[i0] < 1e-12:
            i0 -= 1
        if i1 < self._n_sub_total - 1 and self._sub_starts[i1 + 1] - s < 1e-12:
            i1 += 1
        x0, x1, x2 = float(x[0, 0]), float(x[1, 0]), float(x[2, 0])
        # Lower bound of g'' = |Γ'|² + (Γ − x)·Γ'' on each window sub-interval, with the
        # upper bound of (x − Γ)·Γ'' from the centre/radius boxes of x − Γ and Γ''.
        if i1 - i0 < _SMALL_WINDOW:
            slack = math.inf
            for jj in range(i0, i1 + 1):
                mx, my, mz, cx, cy, cz, rx, ry, rz, vm, inv_a = self._win[jj]
                ax, ay, az = x0 - mx, x1 - my, x2 - mz
                m = vm - (ax * cx + ay * cy + az * cz + abs(ax) * rx + abs(ay) * ry + abs(az) * rz)
                if not m > 0.0:
                    return None
                slack = min(slack, m * inv_a)
        else:
            sl = slice(i0, i1 + 1)
            rc = x - self._midT[:, sl]
            dot_ub = _ONES3 @ (rc * self._wcT[:, sl] + np.abs(rc) * self._wrT[:, sl])
            margin = self._vmin2_minus[sl] - dot_ub
            if not margin.min() > 0.0:
                return None
            slack = float((margin * self._inv_amax[sl]).min())
        rest = lb2.copy()
        rest[i0 : i1 + 1] = np.inf
        return Certificate(
            owner,
            (x0, x1, x2),
            math.sqrt(float(rest.min())),
            slack,
            self._sub_starts[i0],
            self._sub_ends[i1],
        )
