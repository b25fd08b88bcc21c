"""Parametric 3-D fixture curve Γ(s), s ∈ [0, 1], fitted to interaction points (SPEC §3.1).

Points are de-duplicated (a point closer than ``dedup_tol_m`` to the previously kept one
is dropped), parameterised by normalised chord length, and each coordinate is fitted by
the ALGLIB-compatible penalised spline (same M and rho for all three, so they share one
break grid and one design matrix), with rho given or chosen by GCV ("auto"). The pieces are held as
(P, 4, 3) local power coefficients on shared breaks, so a point on the curve is one
polynomial evaluation.
"""

from __future__ import annotations

import bisect
import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import (
    DegenerateGeometryError,
    InvalidInputError,
    NotEnoughPointsError,
)
from services.vf_engine.nearest import NearestPoint, NearestSolver
from services.vf_engine.spline import (
    MIN_AUTO_POINTS,
    check_basis_size,
    check_rho,
    default_basis_size,
    eval_piecewise_cubic,
    penalized_fit_multi,
    smoothing_fit_multi,
)
from services.vf_engine.validate import as_finite_array

FloatArray = NDArray[np.float64]
Smoothing = Literal["alglib", "auto"]

DEFAULT_RHO = 0.0
"""ALGLIB rho for fixture curves with the default M: on a 3 cm half circle from 30–400
points with 0.2 mm noise the fit stays within 0.1–0.5 mm of the circle (rho = 2: 0.3–5 mm)."""
DEFAULT_DEDUP_TOL_M = 1e-4
MIN_CURVE_POINTS = 2
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True, eq=False)
class Curve:
    """A C²-continuous piecewise-cubic curve Γ(s) in [m], s ∈ [0, 1].

    Attributes:
        breaks: (P + 1,) shared break points, 0 … 1.
        coefs: (P, 4, 3) on piece k: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.
        points: (N, 3) the kept (de-duplicated) interaction points in [m].
        params: (N,) their chord-length parameters s_i.
        m: ALGLIB basis size used (P = m − 1), or None for a curve built from pieces.
        rho: ALGLIB rho used (the GCV choice for "auto"), or None.
    """

    breaks: FloatArray
    coefs: FloatArray
    points: FloatArray
    params: FloatArray
    m: int | None = None
    rho: float | None = None
    _length_m: float = field(init=False, repr=False)
    _solver: NearestSolver = field(init=False, repr=False)
    _breaks_list: list[float] = field(init=False, repr=False)
    _d1_coefs: list[tuple[float, ...]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for arr in (self.breaks, self.coefs, self.points, self.params):
            arr.setflags(write=False)  # read-only: the float copies below mirror them
        object.__setattr__(self, "_breaks_list", [float(b) for b in self.breaks])
        # Per piece: c1, 2 c2, 3 c3 (x, y, z each), the coefficients of Γ' as floats.
        d1 = np.concatenate([self.coefs[:, 1], 2.0 * self.coefs[:, 2], 3.0 * self.coefs[:, 3]], 1)
        object.__setattr__(self, "_d1_coefs", [tuple(row) for row in d1.tolist()])
        object.__setattr__(self, "_length_m", _arc_length(self.breaks, self.coefs))
        object.__setattr__(self, "_solver", NearestSolver(self.breaks, self.coefs))

    @property
    def length(self) -> float:
        """Arc length of Γ over [0, 1] in [m]."""
        return self._length_m

    @property
    def n_pieces(self) -> int:
        return int(self.coefs.shape[0])

    def position(self, s: ArrayLike) -> FloatArray:
        """Γ(s) in [m]: (3,) for scalar s, (K, 3) for (K,) s; s is clamped to [0, 1]."""
        if isinstance(s, float) and math.isfinite(s):
            return self._scalar(s, 0)
        return eval_piecewise_cubic(self.breaks, self.coefs, _check_s(s), 0, extrapolate=False)

    def d1(self, s: ArrayLike) -> FloatArray:
        """dΓ/ds in [m] (per unit s), same shapes as :meth:`position`."""
        if isinstance(s, float) and math.isfinite(s):
            return self._scalar(s, 1)
        return eval_piecewise_cubic(self.breaks, self.coefs, _check_s(s), 1, extrapolate=False)

    def _scalar(self, s: float, order: int) -> FloatArray:
        """Γ or Γ' (3,) at one float ``s``: the 200 Hz path, without array dispatch."""
        b = self._breaks_list
        s = min(max(s, b[0]), b[-1])
        k = min(max(bisect.bisect_right(b, s) - 1, 0), len(b) - 2)
        u = s - b[k]
        c = self.coefs[k]  # (4, 3)
        if order == 0:
            out: FloatArray = c[0] + u * (c[1] + u * (c[2] + u * c[3]))
        else:
            out = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3]))
        return out

    def d1_xyz(self, s: float) -> tuple[float, float, float]:
        """dΓ/ds at one float ``s`` (clamped to [0, 1]) as three floats, in [m].

        The same operations as :meth:`d1` on a float, hence the same bits, without the
        numpy calls on (3,) operands that cost more than the arithmetic.
        """
        b = self._breaks_list
        last = len(b) - 2
        s = b[0] if b[0] > s else s  # min(max(s, b[0]), b[-1]), spelled out
        s = b[-1] if b[-1] < s else s
        k = bisect_right(b, s) - 1
        k = 0 if k < 0 else (last if k > last else k)
        u = s - b[k]
        ax, ay, az, bx, by, bz, cx, cy, cz = self._d1_coefs[k]
        return ax + u * (bx + u * cx), ay + u * (by + u * cy), az + u * (bz + u * cz)

    def d2(self, s: ArrayLike) -> FloatArray:
        """d²Γ/ds² in [m], same shapes as :meth:`position`."""
        return eval_piecewise_cubic(self.breaks, self.coefs, _check_s(s), 2, extrapolate=False)

    def nearest(self, x: ArrayLike, s0: float | NearestPoint | None = None) -> NearestPoint:
        """Point of Γ nearest to ``x`` (3,) in [m]; see :class:`NearestSolver`.

        Pass the previous result as ``s0`` when tracking a moving point: its certificate
        then makes the call a few Newton steps. ``s0=None`` runs the global search.
        """
        return self._solver.nearest(x, s0)

    def closest_xyz(
        self, x: tuple[float, float, float], s0: NearestPoint | None = None
    ) -> tuple[float, tuple[float, float, float], NearestPoint]:
        """:meth:`nearest` for a query given as floats, in [m]: (s, Γ(s), the answer, to pass
        back as ``s0`` with the next query)."""
        near = self._solver.nearest_xyz(x, s0)
        p0, p1, p2 = near.point.tolist()
        return near.s, (p0, p1, p2), near


def fit_curve(
    points: ArrayLike,
    *,
    m: int | None = None,
    rho: float = DEFAULT_RHO,
    smoothing: Smoothing = "alglib",
    dedup_tol_m: float = DEFAULT_DEDUP_TOL_M,
) -> Curve:
    """Fit a fixture curve to ordered interaction points.

    Args:
        points: (N, 3) interaction points in [m], in recording order.
        m: ALGLIB basis size (nodes), integer in [4, 5000]; None: ``default_basis_size``
            of the number of kept points (N/3 within [4, 50]).
        rho: ALGLIB log10 penalty (finite, clipped to ±15.65). Ignored for "auto".
        smoothing: "alglib" (penalised spline with the given rho, ALGLIB-compatible) or
            "auto" (the same with one rho for all coordinates chosen by GCV).
        dedup_tol_m: Points closer than this to the previously kept point are dropped,
            in [1e-12, 1] m.

    Raises:
        InvalidInputError: Mis-shaped or non-finite points, bad m/rho/smoothing/tolerance.
        NotEnoughPointsError: Fewer than 2 points (5 for "auto"), also after de-duplication.
        DegenerateGeometryError: All points coincide within ``dedup_tol_m``.
    """
    pts = as_finite_array(points, "points", (None, 3))
    if smoothing not in ("alglib", "auto"):
        raise InvalidInputError(f"smoothing = {smoothing!r}; valid: 'alglib', 'auto'")
    tol = _check_tol(dedup_tol_m)
    need = MIN_AUTO_POINTS if smoothing == "auto" else MIN_CURVE_POINTS
    if pts.shape[0] < need:
        raise NotEnoughPointsError(
            f"need at least {need} interaction points for smoothing={smoothing!r}, "
            f"got {pts.shape[0]}"
        )
    kept = _dedup(pts, tol)
    if kept.shape[0] == 1:
        raise DegenerateGeometryError(
            f"all {pts.shape[0]} points lie within dedup_tol_m = {tol} m of each other; "
            "a curve needs points spread along a path"
        )
    if kept.shape[0] < need:
        raise NotEnoughPointsError(
            f"only {kept.shape[0]} of {pts.shape[0]} points are farther than "
            f"dedup_tol_m = {tol} m apart; smoothing={smoothing!r} needs at least {need}"
        )
    chord = np.sqrt(np.einsum("ij,ij->i", np.diff(kept, axis=0), np.diff(kept, axis=0)))
    cum = np.concatenate([[0.0], np.cumsum(chord)])
    s = cum / cum[-1]
    s[-1] = 1.0
    mm = default_basis_size(kept.shape[0]) if m is None else check_basis_size(m)
    if smoothing == "alglib":
        rr = check_rho(rho)
        breaks, coefs = penalized_fit_multi(s, kept, mm, rr, None)
    else:
        breaks, coefs, rr = smoothing_fit_multi(s, kept, mm, None)
    return Curve(
        breaks=np.ascontiguousarray(breaks),
        coefs=np.ascontiguousarray(coefs),
        points=kept,
        params=s,
        m=mm,
        rho=rr,
    )


def _dedup(pts: FloatArray, tol: float) -> FloatArray:
    """Drop every point closer than ``tol`` to the previously kept one.

    Only points after a short step (or after a dropped point) need the sequential test;
    the loop jumps over runs of long steps, so its cost scales with the dropped points.
    """
    step = np.sqrt(np.einsum("ij,ij->i", np.diff(pts, axis=0), np.diff(pts, axis=0)))
    short = (np.flatnonzero(step < tol) + 1).tolist()  # points after a short step
    if not short:
        return pts.copy()
    p = pts.tolist()
    n = len(p)
    keep = np.ones(n, dtype=bool)
    tol2 = tol * tol
    i = short[0]
    last = i - 1
    while i < n:
        px, py, pz = p[i]
        lx, ly, lz = p[last]
        if (px - lx) ** 2 + (py - ly) ** 2 + (pz - lz) ** 2 >= tol2:
            k = bisect_right(short, i)
            if k == len(short):
                break
            i = short[k]
            last = i - 1  # everything up to the next short step is kept
        else:
            keep[i] = False
            i += 1
    return pts[keep]


def _arc_length(breaks: FloatArray, coefs: FloatArray) -> float:
    """∫‖Γ'‖ ds by 8-point Gauss–Legendre on every piece."""
    h = np.diff(breaks)  # (P,)
    u = 0.5 * h[:, None] * (_GAUSS_X[None, :] + 1.0)  # (P, 8)
    c1, c2, c3 = coefs[:, 1], coefs[:, 2], coefs[:, 3]  # (P, 3)
    uu = u[:, :, None]
    d1 = c1[:, None] + uu * (2.0 * c2[:, None] + uu * (3.0 * c3[:, None]))  # (P, 8, 3)
    speed = np.linalg.norm(d1, axis=2)
    return float(np.sum(0.5 * h[:, None] * _GAUSS_W[None, :] * speed))


def _check_s(s: ArrayLike) -> FloatArray:
    arr = np.asarray(s, dtype=np.float64)
    if arr.ndim > 1:
        raise InvalidInputError(f"s: expected a number or shape (K,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError("s: all entries must be finite (they are clamped to [0, 1])")
    return arr


def _check_tol(tol: object) -> float:
    try:
        t = float(tol)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"dedup_tol_m = {tol!r} must be a number in [1e-12, 1]") from exc
    if not (math.isfinite(t) and 1e-12 <= t <= 1.0):
        raise InvalidInputError(f"dedup_tol_m = {tol!r} is out of range; valid: [1e-12, 1] m")
    return t
