"""1-D penalised regression spline, compatible with ALGLIB ``spline1dfitpenalized(w)``.

The fit reproduces ALGLIB 3.16's algorithm step by step (SPEC §3.1):

* x is mapped to t ∈ [-1, 1] (min(x) -> -1, max(x) -> +1), y is standardised
  ((y - mean) / std) and the weights are divided by max |w|;
* the basis is M natural cubic cardinal splines on the equidistant grid
  t_j = 2j/(M-1) - 1, so the fit is the natural cubic spline through (t_j, c_j);
* c minimises Σ w²(y - S)² + p ∫ S''² + tdecay·|c|², with p = 10^rho·fdmax/admax
  (fdmax: largest squared column norm of the weighted design matrix, admax: largest
  diagonal entry of the penalty matrix), rho clipped to ±(-log10 eps) and the Tikhonov
  term tdecay = fdmax·(1 + p)·10·eps, solved by Cholesky on the normal equations;
* outside [min(x), max(x)] the spline continues linearly (ALGLIB adds linear end pieces).

Because the normal matrix holds p·A next to FᵀF, its condition number κ grows like 10^rho
(and like 10^-rho when there are fewer distinct points than nodes). A one-ulp change of
the matrix moves the fit by ~κ·eps, so ALGLIB's result and ours agree to ~κ·eps and no
better: 1e-8 needs κ ≲ 1e6, i.e. rho ≲ 6 for well-spread data. At rho ≳ 15 with M ≳ 20
ALGLIB's Cholesky fails (info = -4); ours then raises :class:`InvalidInputError`. Also at
rho ≈ 15 the Tikhonov term is as large as the data term, so "infinite" smoothing does not
give the least-squares line but one shrunk towards the mean.

The result is held as a piecewise cubic in the local power basis on each piece, so value
and derivatives are one vectorised Horner evaluation.

:func:`fit_smoothing_auto` chooses rho by generalised cross-validation on the same basis
(Demmler–Reinsch: one eigen-decomposition, then GCV(rho) is closed-form) and returns the
ALGLIB fit for that rho. scipy's ``make_smoothing_spline`` was the first candidate but its
GCV is unusable here: a Python loop over the points (60 ms at 200 points, 0.3 s at 1000),
and on smooth, nearly noise-free data its GCV values are rounding noise or it raises
"ill-posed".
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import InvalidInputError, NotEnoughPointsError
from services.vf_engine.validate import as_finite_array

_EPS = float(np.finfo(np.float64).eps)
RHO_LIMIT = -math.log10(_EPS)
"""|rho| above this is clipped, as ALGLIB does (≈ 15.65)."""
MIN_BASIS = 4
MAX_BASIS = 5000
MIN_AUTO_POINTS = 5
"""Distinct abscissas needed for a meaningful cross-validation."""
GCV_RHO_RANGE = (-12.0, 8.0)
"""rho searched by GCV; at 8 the fit is already the weighted least-squares line."""
MAX_DEFAULT_BASIS = 50

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PenalizedSpline1D:
    """A piecewise cubic y(x), linear outside ``[breaks[0], breaks[-1]]``.

    On piece k, ``y = c0 + c1·u + c2·u² + c3·u³`` with ``u = x - breaks[k]`` and
    ``(c0, c1, c2, c3) = coefs[k]``.
    """

    breaks: FloatArray  # (P + 1,) strictly increasing
    coefs: FloatArray  # (P, 4) local power basis, lowest degree first
    rho: float | None = None  # ALGLIB rho used (the GCV choice for the automatic fit)

    @property
    def x_min(self) -> float:
        return float(self.breaks[0])

    @property
    def x_max(self) -> float:
        return float(self.breaks[-1])

    @property
    def n_pieces(self) -> int:
        return int(self.coefs.shape[0])

    def __call__(self, x: ArrayLike) -> FloatArray | float:
        return self.value(x)

    def value(self, x: ArrayLike) -> FloatArray | float:
        """y(x); a float for scalar x, else an array of x's shape."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 0), x)

    def d1(self, x: ArrayLike) -> FloatArray | float:
        """dy/dx."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 1), x)

    def d2(self, x: ArrayLike) -> FloatArray | float:
        """d²y/dx² (zero outside the data range)."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 2), x)


def eval_piecewise_cubic(
    breaks: FloatArray, coefs: FloatArray, x: ArrayLike, order: int, *, extrapolate: bool = True
) -> FloatArray:
    """Evaluate the ``order``-th derivative (0, 1, 2) of a piecewise cubic.

    Args:
        breaks: (P + 1,) break points.
        coefs: (P, 4) or (P, 4, K) local power coefficients.
        x: Query points, any shape.
        order: 0 (value), 1 or 2.
        extrapolate: True: continue linearly from the end points (value and slope of
            the end piece); False: clamp x to the break range.

    Returns:
        Array of shape ``x.shape`` (+ ``(K,)`` for vector-valued coefficients).
    """
    xq = np.asarray(x, dtype=np.float64)
    lo, hi = breaks[0], breaks[-1]
    xc = np.clip(xq, lo, hi)
    k = np.clip(np.searchsorted(breaks, xc, side="right") - 1, 0, coefs.shape[0] - 1)
    u = xc - breaks[k]
    dx = xq - xc
    if coefs.ndim == 3:  # vector-valued: broadcast over the trailing K axis
        u = u[..., None]
        dx = dx[..., None]
    c0, c1, c2, c3 = np.moveaxis(coefs[k], xq.ndim, 0)  # each x.shape (+ (K,))
    d1 = c1 + u * (2.0 * c2 + u * (3.0 * c3))
    if order == 0:
        v = c0 + u * (c1 + u * (c2 + u * c3))
        return v + d1 * dx if extrapolate else v
    if order == 1:
        return d1
    if order == 2:
        d2 = 2.0 * c2 + u * (6.0 * c3)
        if extrapolate:
            d2 = np.where(dx != 0.0, 0.0, d2)
        return d2
    raise InvalidInputError(f"order = {order!r} is not supported; valid: 0, 1, 2")


def fit_penalized_1d(
    x: ArrayLike, y: ArrayLike, m: int, rho: float, weights: ArrayLike | None = None
) -> PenalizedSpline1D:
    """Fit the ALGLIB penalised regression spline (``spline1dfitpenalized[w]``).

    Args:
        x: (N,) abscissas, any order, duplicates allowed.
        y: (N,) ordinates.
        m: Number of basis functions (grid nodes), integer in [4, 5000].
        rho: Log10 of the penalty, finite; clipped to ±15.65 as ALGLIB does. ALGLIB's
            guide: 2 is moderate smoothing, -15 none.
        weights: (N,) positive weights; as in ALGLIB each squared residual is multiplied
            by weight². None means all ones.

    Returns:
        The fitted spline: pieces on the M equidistant nodes over [min x, max x].

    Raises:
        InvalidInputError: Non-finite or mis-shaped input, bad m, rho or weights.
        NotEnoughPointsError: Fewer than two distinct x values.
    """
    xv, yv, wv = _check_xyw(x, y, weights)
    mm = check_basis_size(m)
    rr = check_rho(rho)
    breaks, coefs = penalized_fit_multi(xv, yv[:, None], mm, rr, wv)
    return _make_spline(breaks, coefs[:, :, 0], rr)


def fit_smoothing_auto(
    x: ArrayLike, y: ArrayLike, weights: ArrayLike | None = None, m: int | None = None
) -> PenalizedSpline1D:
    """Penalised spline with rho chosen by generalised cross-validation (GCV).

    The result equals ``fit_penalized_1d(x, y, m, result.rho, weights)``; rho is searched
    over :data:`GCV_RHO_RANGE`.

    Args:
        x, y, weights: As for :func:`fit_penalized_1d`.
        m: Basis size in [4, 5000]; None: :func:`default_basis_size` of the point count.

    Raises:
        InvalidInputError: Non-finite or mis-shaped input, bad m, non-positive weights.
        NotEnoughPointsError: Fewer than five distinct x values.
    """
    xv, yv, wv = _check_xyw(x, y, weights, min_distinct=MIN_AUTO_POINTS)
    mm = default_basis_size(xv.shape[0]) if m is None else check_basis_size(m)
    breaks, coefs, rho = smoothing_fit_multi(xv, yv[:, None], mm, wv)
    return _make_spline(breaks, coefs[:, :, 0], rho)


def default_basis_size(n_points: int) -> int:
    """Default M for N points: one node per ~3 points, within [4, 50]."""
    return int(min(max(MIN_BASIS, round(n_points / 3)), MAX_DEFAULT_BASIS))


@dataclass(frozen=True)
class _Design:
    """What a fit needs besides the ordinates: scaled, weighted design and penalty."""

    xa: float
    xb: float
    m: int
    Fw: FloatArray  # (N, m) weighted design matrix
    wn: FloatArray  # (N,) weights scaled to max 1
    K: FloatArray  # (m, m) c -> second derivatives at the nodes
    A: FloatArray  # (m, m) penalty matrix
    fdmax: float
    admax: float


def _design(x: FloatArray, m: int, w: FloatArray | None) -> _Design:
    xa, xb = float(x.min()), float(x.max())
    # ALGLIB lsfitscalexy: [xa, xb] -> [-1, 1], weights divided by max |w|.
    ts = 2.0 * (x - 0.5 * (xa + xb)) / (xb - xa)
    wn = np.ones(x.shape[0]) if w is None else np.abs(w) / np.max(np.abs(w))
    K, A, admax = _basis_operators(m)
    Fw = _design_matrix(ts, K, m, 2.0 / (m - 1)) * wn[:, None]
    fdmax = float(np.max(np.einsum("ij,ij->j", Fw, Fw)))
    return _Design(xa, xb, m, Fw, wn, K, A, fdmax, admax)


def penalized_fit_multi(
    x: FloatArray, Y: FloatArray, m: int, rho: float, w: FloatArray | None
) -> tuple[FloatArray, FloatArray]:
    """ALGLIB penalised fit of K ordinate columns on one abscissa set (inputs checked).

    Args:
        x: (N,) finite, at least two distinct values.
        Y: (N, K) finite.
        m: Basis size >= 4.
        rho: Finite.
        w: (N,) positive weights or None.

    Returns:
        breaks (m,), coefs (m - 1, 4, K) in the local power basis of x.
    """
    return _solve(_design(x, m, w), Y, rho)


def smoothing_fit_multi(
    x: FloatArray, Y: FloatArray, m: int, w: FloatArray | None
) -> tuple[FloatArray, FloatArray, float]:
    """As :func:`penalized_fit_multi` with one rho for all columns chosen by GCV."""
    design = _design(x, m, w)
    rho = _gcv_rho(design, Y)
    return (*_solve(design, Y, rho), rho)


def _solve(d: _Design, Y: FloatArray, rho: float) -> tuple[FloatArray, FloatArray]:
    m = d.m
    # ALGLIB lsfitscalexy standardises y: (y - mean) / std (with its fallbacks for std = 0).
    sa = Y.mean(axis=0)  # (K,)
    sb = np.sqrt(np.mean((Y - sa) ** 2, axis=0)) + sa
    sb = np.where(sb == sa, 2.0 * sa, sb)
    sb = np.where(sb == sa, sa + 1.0, sb)
    Ys = (Y - sa) / (sb - sa)
    lam = 10.0 ** min(max(rho, -RHO_LIMIT), RHO_LIMIT)
    pdecay = lam * d.fdmax / d.admax
    tdecay = d.fdmax * (1.0 + pdecay) * 10.0 * _EPS
    N = d.Fw.T @ d.Fw
    N += pdecay * d.A
    N.flat[:: m + 1] += tdecay
    rhs = d.Fw.T @ (Ys * d.wn[:, None])  # (m, K)
    try:
        c = scipy.linalg.cho_solve(scipy.linalg.cho_factor(N, lower=True), rhs)
    except np.linalg.LinAlgError as exc:  # ALGLIB reports info = -4 in the same regime
        raise InvalidInputError(
            f"penalised spline normal equations are numerically singular (m={m}, rho={rho}); "
            "valid: rho <= 8 (larger values only add rounding noise) or a smaller m"
        ) from exc
    M2 = d.K @ c  # (m, K) second derivatives at the nodes (t units)
    h = 2.0 / (m - 1)
    # Natural cubic spline through (t_j, c_j) with second derivatives M2, per piece.
    c1 = (c[1:] - c[:-1]) / h - h * (2.0 * M2[:-1] + M2[1:]) / 6.0
    c2 = 0.5 * M2[:-1]
    c3 = (M2[1:] - M2[:-1]) / (6.0 * h)
    alpha = 2.0 / (d.xb - d.xa)  # dt/dx
    coefs = np.stack([c[:-1], c1 * alpha, c2 * alpha**2, c3 * alpha**3], axis=1) * (sb - sa)
    coefs[:, 0, :] += sa
    breaks = d.xa + (d.xb - d.xa) * (np.arange(m) / (m - 1))
    breaks[-1] = d.xb
    return breaks, coefs


def _gcv_rho(d: _Design, Y: FloatArray) -> float:
    """rho minimising GCV = n·RSS / (n − tr H)², summed over the columns of Y.

    With G = FᵀW²F = LLᵀ and L⁻¹AL⁻ᵀ = U diag(μ) Uᵀ, the fit at penalty p shrinks the
    components b = UᵀL⁻¹FᵀW²y by 1/(1 + pμ): tr H = Σ 1/(1 + pμ) and RSS = RSS₀ +
    Σ b²(pμ/(1 + pμ))² (RSS₀: unpenalised residual). The tiny Tikhonov term is ignored.
    """
    n = d.Fw.shape[0]
    G = d.Fw.T @ d.Fw
    G.flat[:: d.m + 1] += 1e-12 * d.fdmax  # G may be singular (fewer points than nodes)
    L = np.linalg.cholesky(G)
    X = scipy.linalg.solve_triangular(L, d.A, lower=True)
    S = scipy.linalg.solve_triangular(L, X.T, lower=True)
    mu, U = np.linalg.eigh(0.5 * (S + S.T))
    mu = np.maximum(mu, 0.0)
    Yw = (Y - Y.mean(axis=0)) * d.wn[:, None]
    z = scipy.linalg.solve_triangular(L, d.Fw.T @ Yw, lower=True)  # (m, K)
    b2 = np.sum((U.T @ z) ** 2, axis=1)  # (m,)
    c0 = scipy.linalg.solve_triangular(L, z, lower=True, trans="T")
    rss0 = float(np.sum((Yw - d.Fw @ c0) ** 2))
    scale = d.fdmax / d.admax

    def gcv(rho: FloatArray) -> FloatArray:
        pm = (10.0**rho * scale)[:, None] * mu[None, :]  # (R, m)
        shrink = 1.0 / (1.0 + pm)
        rss = rss0 + np.sum(b2 * (pm * shrink) ** 2, axis=1)
        dof = n - np.sum(shrink, axis=1)
        return np.where(dof > 1e-6 * n, n * rss / np.maximum(dof, 1e-300) ** 2, np.inf)

    lo, hi = GCV_RHO_RANGE
    grid = np.linspace(lo, hi, 201)
    k = int(np.argmin(gcv(grid)))
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 41)
    return float(fine[int(np.argmin(gcv(fine)))])


@lru_cache(maxsize=64)
def _basis_operators(m: int) -> tuple[FloatArray, FloatArray, float]:
    """Operators of the natural-cubic cardinal basis on the M-node grid over [-1, 1].

    Returns:
        K (m, m): second derivatives at the nodes, ``M'' = K @ c``;
        A (m, m): penalty ``A_ij = ∫ B_i'' B_j''``; admax = max |A_ii|.
    """
    h = 2.0 / (m - 1)
    # Interior rows of the natural-spline moment equations (uniform grid).
    n_in = m - 2
    T = np.zeros((n_in, n_in))
    idx = np.arange(n_in)
    T[idx, idx] = 2.0 * h / 3.0
    T[idx[1:], idx[:-1]] = h / 6.0
    T[idx[:-1], idx[1:]] = h / 6.0
    R = np.zeros((n_in, m))
    R[idx, idx] = 1.0 / h
    R[idx, idx + 1] = -2.0 / h
    R[idx, idx + 2] = 1.0 / h
    K = np.zeros((m, m))
    K[1:-1] = np.linalg.solve(T, R)
    # B_i'' is piecewise linear: ∫ over a piece of f·g = h/3 (fa ga + fb gb) + h/6 (fa gb + fb ga).
    Q = np.zeros((m, m))
    d = np.full(m, 2.0 * h / 3.0)
    d[[0, -1]] = h / 3.0
    Q[np.arange(m), np.arange(m)] = d
    Q[np.arange(m - 1), np.arange(1, m)] = h / 6.0
    Q[np.arange(1, m), np.arange(m - 1)] = h / 6.0
    A = K.T @ Q @ K
    A = 0.5 * (A + A.T)
    for arr in (K, A):
        arr.setflags(write=False)
    return K, A, float(np.max(np.abs(np.diag(A))))


def _design_matrix(ts: FloatArray, K: FloatArray, m: int, h: float) -> FloatArray:
    """F[i, b] = B_b(t_i) for the natural cardinal basis (ts in [-1, 1])."""
    n = ts.shape[0]
    k = np.clip(np.floor((ts + 1.0) / h).astype(np.intp), 0, m - 2)
    B = (ts - (2.0 * k / (m - 1) - 1.0)) / h
    A = 1.0 - B
    hh = h * h / 6.0
    F = (((A**3 - A) * hh)[:, None]) * K[k] + (((B**3 - B) * hh)[:, None]) * K[k + 1]
    rows = np.arange(n)
    F[rows, k] += A
    F[rows, k + 1] += B
    return F


def _make_spline(breaks: FloatArray, coefs: FloatArray, rho: float) -> PenalizedSpline1D:
    b = np.ascontiguousarray(breaks, dtype=np.float64)
    c = np.ascontiguousarray(coefs, dtype=np.float64)
    b.setflags(write=False)
    c.setflags(write=False)
    return PenalizedSpline1D(breaks=b, coefs=c, rho=rho)


def _scalar_or_array(v: FloatArray, x: ArrayLike) -> FloatArray | float:
    return float(v) if np.ndim(x) == 0 else v


def _check_xyw(
    x: ArrayLike, y: ArrayLike, weights: ArrayLike | None, min_distinct: int = 2
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    xv = as_finite_array(x, "x", (None,))
    yv = as_finite_array(y, "y", (None,))
    if xv.shape[0] != yv.shape[0]:
        raise InvalidInputError(
            f"x and y must have the same length; got {xv.shape[0]} and {yv.shape[0]}"
        )
    wv = None
    if weights is not None:
        wv = as_finite_array(weights, "weights", (xv.shape[0],))
        if np.any(wv <= 0.0):
            raise InvalidInputError(
                f"weights must all be > 0; got minimum {float(wv.min())!r} "
                "(drop a point instead of giving it weight 0)"
            )
    n_distinct = int(np.unique(xv).shape[0])
    if n_distinct < min_distinct:
        raise NotEnoughPointsError(
            f"need at least {min_distinct} distinct x values, got {n_distinct} "
            f"(from {xv.shape[0]} points)"
        )
    return xv, yv, wv


def check_basis_size(m: object) -> int:
    if isinstance(m, bool | np.bool_):
        raise InvalidInputError(f"m = {m!r} must be an integer in [{MIN_BASIS}, {MAX_BASIS}]")
    try:
        mm = operator.index(m)  # type: ignore[arg-type]
    except TypeError as exc:
        raise InvalidInputError(
            f"m = {m!r} must be an integer in [{MIN_BASIS}, {MAX_BASIS}]"
        ) from exc
    if not MIN_BASIS <= mm <= MAX_BASIS:
        raise InvalidInputError(f"m = {mm} is out of range; valid: [{MIN_BASIS}, {MAX_BASIS}]")
    return int(mm)


def check_rho(rho: object) -> float:
    try:
        r = float(rho)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"rho = {rho!r} must be a finite number") from exc
    if not math.isfinite(r):
        raise InvalidInputError(
            f"rho = {rho!r} must be finite (values beyond ±{RHO_LIMIT:.2f} are clipped)"
        )
    return r
