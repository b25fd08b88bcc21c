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

This module is the public entry point; each part lives in its own module:

* :mod:`services.vf_engine.cardinal_basis`: the basis, its penalty matrix, the design
  matrix and the basis size M;
* :mod:`services.vf_engine.penalized_fit`: the fit for a given rho and how well it can
  agree with ALGLIB (conditioning);
* :mod:`services.vf_engine.gcv_smoothing`: the fit with rho chosen by generalised
  cross-validation (:func:`fit_smoothing_auto`);
* :mod:`services.vf_engine.piecewise_cubic`: the result type and the vectorised
  evaluation of value and derivatives.
"""

from __future__ import annotations

from services.vf_engine.cardinal_basis import (
    MAX_BASIS,
    MAX_DEFAULT_BASIS,
    MIN_BASIS,
    build_design,
    check_basis_size,
    default_basis_size,
)
from services.vf_engine.gcv_smoothing import (
    GCV_RHO_RANGE,
    MIN_AUTO_POINTS,
    fit_smoothing_auto,
    smoothing_fit_multi,
)
from services.vf_engine.penalized_fit import (
    RHO_LIMIT,
    check_rho,
    fit_penalized_1d,
    penalized_fit_multi,
)
from services.vf_engine.piecewise_cubic import FloatArray, PenalizedSpline1D, eval_piecewise_cubic

__all__ = [
    "GCV_RHO_RANGE",
    "MAX_BASIS",
    "MAX_DEFAULT_BASIS",
    "MIN_AUTO_POINTS",
    "MIN_BASIS",
    "RHO_LIMIT",
    "FloatArray",
    "PenalizedSpline1D",
    "check_basis_size",
    "check_rho",
    "default_basis_size",
    "eval_piecewise_cubic",
    "fit_penalized_1d",
    "fit_smoothing_auto",
    "penalized_fit_multi",
    "smoothing_fit_multi",
]

_design = build_design  # the old private name, still used by tests/vf_engine/test_spline.py
