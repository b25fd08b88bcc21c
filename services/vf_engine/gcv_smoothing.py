"""Penalised spline with rho chosen automatically by generalised cross-validation (GCV).

GCV runs on the same :mod:`~services.vf_engine.cardinal_basis` design as the ALGLIB fit
(Demmler–Reinsch: one eigen-decomposition, then GCV(rho) is closed-form) and the result
is the ALGLIB fit for that rho. scipy's ``make_smoothing_spline`` was the first candidate
but its GCV is unusable here: a Python loop over the points (60 ms at 200 points, 0.3 s
at 1000), and on smooth, nearly noise-free data its GCV values are rounding noise or it
raises "ill-posed".
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.cardinal_basis import (
    Design,
    build_design,
    check_basis_size,
    default_basis_size,
)
from services.vf_engine.penalized_fit import check_xyw, solve_penalized
from services.vf_engine.piecewise_cubic import PenalizedSpline1D, make_spline

MIN_AUTO_POINTS = 5
"""Distinct abscissas needed for a meaningful cross-validation."""
GCV_RHO_RANGE = (-12.0, 8.0)
"""rho searched by GCV; at 8 the fit is already the weighted least-squares line."""

FloatArray = NDArray[np.float64]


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
    xv, yv, wv = check_xyw(x, y, weights, min_distinct=MIN_AUTO_POINTS)
    mm = default_basis_size(xv.shape[0]) if m is None else check_basis_size(m)
    breaks, coefs, rho = smoothing_fit_multi(xv, yv[:, None], mm, wv)
    return make_spline(breaks, coefs[:, :, 0], rho)


def smoothing_fit_multi(
    x: FloatArray, Y: FloatArray, m: int, w: FloatArray | None
) -> tuple[FloatArray, FloatArray, float]:
    """As :func:`penalized_fit_multi` with one rho for all columns chosen by GCV."""
    design = build_design(x, m, w)
    rho = _gcv_rho(design, Y)
    return (*solve_penalized(design, Y, rho), rho)


def _gcv_rho(d: Design, Y: FloatArray) -> float:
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
