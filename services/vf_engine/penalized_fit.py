"""ALGLIB's penalised regression spline fit for a given rho (``spline1dfitpenalized(w)``).

On the :mod:`~services.vf_engine.cardinal_basis` design, y is standardised
((y - mean) / std) and c minimises Σ w²(y - S)² + p ∫ S''² + tdecay·|c|², with
p = 10^rho·fdmax/admax (fdmax: largest squared column norm of the weighted design matrix,
admax: largest diagonal entry of the penalty matrix), rho clipped to ±(-log10 eps) and the
Tikhonov term tdecay = fdmax·(1 + p)·10·eps, solved by Cholesky on the normal equations.

Because the normal matrix holds p·A next to FᵀF, its condition number κ grows like 10^rho
(and like 10^-rho when there are fewer distinct points than nodes). A one-ulp change of
the matrix moves the fit by ~κ·eps, so ALGLIB's result and ours agree to ~κ·eps and no
better: 1e-8 needs κ ≲ 1e6, i.e. rho ≲ 6 for well-spread data. At rho ≳ 15 with M ≳ 20
ALGLIB's Cholesky fails (info = -4); ours then raises :class:`InvalidInputError`. Also at
rho ≈ 15 the Tikhonov term is as large as the data term, so "infinite" smoothing does not
give the least-squares line but one shrunk towards the mean.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.cardinal_basis import Design, build_design, check_basis_size
from services.vf_engine.errors import InvalidInputError, NotEnoughPointsError
from services.vf_engine.piecewise_cubic import PenalizedSpline1D, make_spline
from services.vf_engine.validate import as_finite_array

_EPS = float(np.finfo(np.float64).eps)
RHO_LIMIT = -math.log10(_EPS)
"""|rho| above this is clipped, as ALGLIB does (≈ 15.65)."""

FloatArray = NDArray[np.float64]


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
    xv, yv, wv = check_xyw(x, y, weights)
    mm = check_basis_size(m)
    rr = check_rho(rho)
    breaks, coefs = penalized_fit_multi(xv, yv[:, None], mm, rr, wv)
    return make_spline(breaks, coefs[:, :, 0], rr)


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
    return solve_penalized(build_design(x, m, w), Y, rho)


def solve_penalized(d: Design, Y: FloatArray, rho: float) -> tuple[FloatArray, FloatArray]:
    """The fit of the columns of Y (N, K) on design d at rho: breaks (m,), coefs (m-1, 4, K)."""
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


def check_xyw(
    x: ArrayLike, y: ArrayLike, weights: ArrayLike | None, min_distinct: int = 2
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Checked (N,) x, y and weights (or None) with at least ``min_distinct`` distinct x."""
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
