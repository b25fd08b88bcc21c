"""Nearest point on a piecewise-cubic 3-D curve Γ(s), s ∈ [0, 1] (SPEC §3.2).

Minimises g(s) = ½‖x − Γ(s)‖² by Newton on g'(s) = 0,

    s ← clamp(s − g'/g''),  g' = (Γ − x)·Γ',  g'' = Γ'·Γ' + (Γ − x)·Γ'',

with g'' := Γ'·Γ' where the curvature term makes it non-positive; the piece is looked up
again at every step, so iterates cross piece boundaries freely.

A warm-started answer is only returned when it is *certified* global:

* every sub-interval J of the curve (each piece split in a few parts) has a box that
  contains Γ(J) (the box of its Bernstein control points); if the box is farther from x
  than the Newton distance d, J cannot hold a closer point;
* the remaining sub-intervals must form one run containing s̄ on which g is provably
  convex: g'' ≥ min|Γ'|² − max (x − Γ)·Γ'' > 0 (interval bounds over the box), so s̄ is
  the only minimum there.

The certificate is kept in the returned :class:`NearestPoint`; passed back as ``s0`` with
the next (nearby) query, it is re-used while the query moved less than its slack (the
distance margins above shrink by at most the motion), which makes the tracking path a
few scalar Newton steps. Otherwise the global search runs: first Newton from the nearest
sub-interval end, kept if certified; failing that (points near the medial axis or beyond
a centre of curvature) the exhaustive search: g' on a cubic piece is a quintic, whose
roots on all pieces not excluded by their boxes come from one batched companion-matrix
eigenvalue call; the best candidates (roots and s = 0, 1) are polished by Newton.

Assumes Γ is C¹ (true for the fitted curves, which are C²): convexity on a window that
spans piece boundaries relies on g' being continuous.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import InvalidInputError
from services.vf_engine.validate import as_finite_array

FloatArray = NDArray[np.float64]

TOL_DISTANCE_M = 1e-10
"""Two distances closer than this count as equal when excluding parts of the curve."""
CERT_MARGIN_M = 2e-3
"""Extra reach of a certificate's window: it is re-used while the query moves ~1 mm."""
_NEWTON_MAX_IT = 40
_NEWTON_TOL_M = 1e-13  # |Δs|·|Γ'| below which Newton has converged (plus rounding level)
_N_POLISH = 8  # at most this many global candidates are polished by Newton
_POLISH_MARGIN_M = 1e-7  # ... those within this of the best polished distance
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


@dataclass(frozen=True, slots=True)
class NearestPoint:
    """The point of the curve nearest to a query point.

    Attributes:
        s: Curve parameter of the nearest point, in [0, 1].
        point: (3,) Γ(s) in [m].
        distance_m: ‖x − Γ(s)‖ in [m].
        certificate: Global-optimality certificate (pass this object back as ``s0``).
    """

    s: float
    point: FloatArray  # (3,)
    distance_m: float
    certificate: Certificate | None = field(default=None, repr=False, compare=False)


class NearestSolver:
    """Nearest-point queries on one piecewise cubic (immutable after construction).

    Args:
        breaks: (P + 1,) increasing break points, breaks[0] = 0, breaks[-1] = 1.
        coefs: (P, 4, 3) local power coefficients: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.
    """

    def __init__(self, breaks: FloatArray, coefs: FloatArray) -> None:
        b = np.asarray(breaks, dtype=np.float64)
        c = np.asarray(coefs, dtype=np.float64)
        n_p = c.shape[0]
        self._n_pieces = n_p
        self._br: list[float] = b.tolist()
        self._last = n_p - 1
        speed = float(np.max(np.linalg.norm(c[:, 1], axis=1))) if n_p else 0.0
        self._tol2 = (_NEWTON_TOL_M + 1e-15 * speed) ** 2  # Δs is resolved to ~eps only
        a0, a1, a2, a3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]  # (P, 3) each
        # Per piece, per coordinate: a0, a1, a2, a3, 2a2, 3a3, 6a3 (for value, Γ', Γ'').
        per = np.stack([a0, a1, a2, a3, 2 * a2, 3 * a3, 6 * a3], axis=1)  # (P, 7, 3)
        self._cf: list[tuple[float, ...]] = [
            tuple(row) for row in np.transpose(per, (0, 2, 1)).reshape(n_p, 21).tolist()
        ]
        self._build_subintervals(b, c)
        self._build_quintics(b, c)

    # ------------------------------------------------------------------ public

    def nearest(self, x: ArrayLike, s0: float | NearestPoint | None = None) -> NearestPoint:
        """Nearest point to ``x``; warm-started from ``s0`` if given.

        Args:
            x: (3,) query point in [m].
            s0: None (global search), a start parameter (clamped to [0, 1]), or the
                previous :class:`NearestPoint` of this curve (re-uses its certificate).

        Returns:
            The global minimum of ‖x − Γ(s)‖ over s ∈ [0, 1] (to 1e-10 m).

        Raises:
            InvalidInputError: x is not 3 finite numbers or s0 is not finite.
        """
        x0, x1, x2 = _coerce_point(x)
        if s0 is None:
            return self._global(x0, x1, x2)
        cert: Certificate | None = None
        if isinstance(s0, NearestPoint):
            s_start = s0.s
            cert = s0.certificate
            if cert is not None and cert.owner is not self:
                cert = None
        else:
            try:
                s_start = float(s0)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(
                    f"s0 = {s0!r} must be None, a number in [0, 1] or a NearestPoint"
                ) from exc
            if not math.isfinite(s_start):
                raise InvalidInputError(f"s0 = {s0!r} must be finite (it is clamped to [0, 1])")
        s_start = 0.0 if s_start < 0.0 else (1.0 if s_start > 1.0 else s_start)
        res = self._newton(x0, x1, x2, s_start)
        if res is None:
            return self._global(x0, x1, x2)
        s, px, py, pz, d = res
        if cert is not None:
            cx, cy, cz = cert.x
            moved = math.sqrt((x0 - cx) ** 2 + (x1 - cy) ** 2 + (x2 - cz) ** 2)
            if (
                moved < cert.slack_m
                and d - TOL_DISTANCE_M <= cert.clearance_m - moved
                and cert.s_lo <= s <= cert.s_hi
            ):
                return NearestPoint(s, np.array((px, py, pz)), d, cert)
        new_cert = self._certify(x0, x1, x2, s, d)
        if new_cert is None:
            return self._global(x0, x1, x2)
        return NearestPoint(s, np.array((px, py, pz)), d, new_cert)

    def nearest_global(self, x: ArrayLike) -> NearestPoint:
        """Nearest point by the global search only (no warm start)."""
        return self._global(*_coerce_point(x))

    # ------------------------------------------------------------------ Newton

    def _newton(
        self, x0: float, x1: float, x2: float, s: float
    ) -> tuple[float, float, float, float, float] | None:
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

    # ------------------------------------------------------------------ certificate

    def _build_subintervals(self, b: FloatArray, c: FloatArray) -> None:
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
        self._sub_piece = piece
        knots = np.append(p0, (p0[-1] + p1[-1] + p2[-1] + p3[-1])[None], axis=0)  # (J+1, 3)
        self._knotsT = np.ascontiguousarray(knots.T)
        self._knot_s_list: list[float] = [*s_start.tolist(), float(b[-1])]

    def _certify(self, x0: float, x1: float, x2: float, s: float, d: float) -> Certificate | None:
        """Certificate that s (distance d) is the global minimum for x, or None.

        First with a window reaching ``CERT_MARGIN_M`` (+ d/4) beyond d, so the certificate
        stays valid while the query moves by about half that; then with the tightest one.
        """
        x = np.array(((x0,), (x1,), (x2,)))  # (3, 1)
        lb2 = self._box_dist2(x)
        j = min(max(bisect_right(self._sub_starts, s) - 1, 0), self._n_sub_total - 1)
        wide = d + CERT_MARGIN_M + 0.25 * d
        cert = self._window_certificate(x, lb2, j, s, wide * wide)
        if cert is None:
            tight = d - TOL_DISTANCE_M
            cert = self._window_certificate(x, lb2, j, s, tight * tight if tight > 0.0 else 0.0)
        return cert

    def _window_certificate(
        self, x: FloatArray, lb2: FloatArray, j: int, s: float, thr2: float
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
            self,
            (x0, x1, x2),
            math.sqrt(float(rest.min())),
            slack,
            self._sub_starts[i0],
            self._sub_ends[i1],
        )

    def _box_dist2(self, x: FloatArray) -> FloatArray:
        """(J,) squared distance from x (3, 1) to every sub-interval box."""
        e = np.maximum(self._loT - x, x - self._hiT)
        np.maximum(e, 0.0, out=e)
        e *= e
        return _ONES3 @ e

    # ------------------------------------------------------------------ global

    def _build_quintics(self, b: FloatArray, c: FloatArray) -> None:
        """Static parts of g'(s)·h on each piece as a quintic in v = (s − b_k)/h_k ∈ [0, 1]."""
        h = np.diff(b)
        A = c * (h[:, None] ** np.arange(4))[:, :, None]  # (P, 4, 3) coefficients in v
        a0, a1, a2, a3 = A[:, 0], A[:, 1], A[:, 2], A[:, 3]

        def dot(p: FloatArray, q: FloatArray) -> FloatArray:
            return np.einsum("ij,ij->i", p, q)

        # (Γ − x)·Γ_v with Γ_v = a1 + 2 a2 v + 3 a3 v²; the x-terms are added per query.
        q = np.stack(
            [
                dot(a0, a1),
                2 * dot(a0, a2) + dot(a1, a1),
                3 * dot(a0, a3) + 3 * dot(a1, a2),
                4 * dot(a1, a3) + 2 * dot(a2, a2),
                5 * dot(a2, a3),
                3 * dot(a3, a3),
            ],
            axis=1,
        )  # (P, 6)
        self._q_static = q
        self._q_x = np.stack([a1, 2 * a2, 3 * a3], axis=1)  # (P, 3, 3): q_j -= E_j · x
        self._qa = A  # for vectorised evaluation in v
        self._h = h
        self._b0 = b[:-1]

    def _global(self, x0: float, x1: float, x2: float) -> NearestPoint:
        x = np.array((x0, x1, x2))
        xc = x[:, None]
        dk = self._knotsT - xc
        dk *= dk
        d2k = _ONES3 @ dk  # (J+1,) squared distances at the sub-interval ends
        i_best = int(np.argmin(d2k))
        # Cheap first try: Newton from the nearest sub-interval end, kept if certified.
        res = self._newton(x0, x1, x2, self._knot_s_list[i_best])
        if res is not None:
            cert = self._certify(x0, x1, x2, res[0], res[4])
            if cert is not None:
                return NearestPoint(res[0], np.array(res[1:4]), res[4], cert)
        # Exhaustive: every minimum of g is a root of some piece's g' or an end point.
        ub2 = float(d2k[i_best])
        lb2 = self._box_dist2(xc)
        # Pieces whose boxes are all farther than some point of the curve cannot win.
        keep = np.zeros(self._n_pieces, dtype=bool)
        keep[self._sub_piece[lb2 <= ub2 * (1.0 + 1e-9)]] = True
        pieces = np.flatnonzero(keep)
        q = self._q_static[pieces]
        q[:, :3] -= self._q_x[pieces] @ x
        v = _quintic_roots_real_part(q)  # (K, 5) in [0, 1]
        A = self._qa[pieces]  # (K, 4, 3)
        vv = v[:, :, None]
        dr = A[:, None, 0] - x + vv * (A[:, None, 1] + vv * (A[:, None, 2] + vv * A[:, None, 3]))
        dr *= dr
        d2r = (dr @ _ONES3).ravel()
        s_r = (self._b0[pieces, None] + self._h[pieces, None] * v).ravel()
        cand_s = [*s_r.tolist(), 0.0, 1.0]
        cand_d2 = [*d2r.tolist(), float(d2k[0]), float(d2k[-1])]
        order = sorted(range(len(cand_d2)), key=cand_d2.__getitem__)
        best = self._polish(x0, x1, x2, cand_s[order[0]], cand_d2[order[0]])
        for i in order[1:_N_POLISH]:
            if math.sqrt(cand_d2[i]) > best[4] + _POLISH_MARGIN_M:
                break
            res = self._polish(x0, x1, x2, cand_s[i], cand_d2[i])
            if res[4] < best[4]:
                best = res
        s, px, py, pz, d = best
        return NearestPoint(s, np.array((px, py, pz)), d, self._certify(x0, x1, x2, s, d))

    def _polish(
        self, x0: float, x1: float, x2: float, s: float, d2: float
    ) -> tuple[float, float, float, float, float]:
        """Newton from a global candidate; the candidate itself if Newton fails."""
        res = self._newton(x0, x1, x2, s)
        if res is None or res[4] * res[4] > d2:
            px, py, pz = self._point(s)
            return s, px, py, pz, math.sqrt(d2)
        return res

    def _point(self, s: float) -> tuple[float, float, float]:
        k = min(max(bisect_right(self._br, s) - 1, 0), self._last)
        a = self._cf[k]
        u = s - self._br[k]
        return (
            a[0] + u * (a[1] + u * (a[2] + u * a[3])),
            a[7] + u * (a[8] + u * (a[9] + u * a[10])),
            a[14] + u * (a[15] + u * (a[16] + u * a[17])),
        )


def _quintic_roots_real_part(q: FloatArray) -> FloatArray:
    """Real parts of the roots of Σ q[:, j] v^j (K quintics), clipped to [0, 1].

    Every real root in [0, 1] is among them (complex pairs only add harmless candidates).
    A vanishing leading coefficient (a piece of lower degree) is replaced by a tiny
    positive one, which only adds roots far outside [0, 1].
    """
    k = q.shape[0]
    if k == 0:
        return np.zeros((0, 5))
    scale = np.max(np.abs(q), axis=1)
    scale[scale == 0.0] = 1.0
    qn = q / scale[:, None]
    lead = np.maximum(qn[:, 5], 1e-13)  # q5 = 3|a3|² ≥ 0
    comp = np.zeros((k, 5, 5))
    comp[:, 0, :] = -qn[:, 4::-1] / lead[:, None]
    comp[:, np.arange(1, 5), np.arange(4)] = 1.0
    roots = np.linalg.eigvals(comp)
    return np.clip(roots.real, 0.0, 1.0)


def _coerce_point(x: ArrayLike) -> tuple[float, float, float]:
    if type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64:
        x0, x1, x2 = x.tolist()
    else:
        x0, x1, x2 = as_finite_array(x, "x", (3,)).tolist()
    if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
        raise InvalidInputError(f"x: all entries must be finite, got {x!r}")
    return x0, x1, x2
