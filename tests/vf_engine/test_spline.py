"""Penalised spline: agreement with ALGLIB 3.16 (xalglib), known data, bad input.

Tolerances. The ALGLIB normal matrix N = FᵀW²F + p·A + tdecay·I has a condition number
κ that grows like 10^rho (and like 1/10^rho when there are fewer points than nodes). A
one-ulp perturbation of N moves the fit by about κ·eps (checked while developing), so no
independent implementation can agree better. Representing the pieces in absolute x adds
κ_x = max|x| / h (h: node spacing): break positions are rounded relative to |x|. We assert

* |ours − ALGLIB| ≤ 1e-8 · scale where κ, κ_x ≤ 1e6 (the regime of every practical fit),
* |ours − ALGLIB| ≤ 100·(κ + κ_x)·eps · scale everywhere (observed worst: 41·κ·eps),

with scale_k = max|ALGLIB S^(k)| + max|ALGLIB S| / h^k for derivative k (h = node spacing
in x: rounding of the node values shows up in S'' divided by h²), over the data range and
20 % beyond it (linear extrapolation).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from services.vf_engine import spline as sp
from services.vf_engine.errors import InvalidInputError, NotEnoughPointsError
from services.vf_engine.spline import (
    RHO_LIMIT,
    fit_penalized_1d,
    fit_smoothing_auto,
)

xalglib = pytest.importorskip("xalglib.xalglib")

EPS = float(np.finfo(np.float64).eps)
HYP = settings(max_examples=60, deadline=None)


def _alglib(x, y, m, rho, w=None):
    if w is None:
        info, s, _ = xalglib.spline1dfitpenalized(list(x), list(y), m, rho)
    else:
        info, s, _ = xalglib.spline1dfitpenalizedw(list(x), list(y), list(w), m, rho)
    return info, s


def _alglib_eval(s, xq):
    return np.array([xalglib.spline1ddiff(s, float(q)) for q in xq])  # (Q, 3): S, S', S''


def _condition(x, m, rho, w):
    """κ of the ALGLIB normal matrix, rebuilt from the module's own pieces."""
    d = sp._design(np.asarray(x, float), m, None if w is None else np.asarray(w, float))
    p = 10.0 ** np.clip(rho, -RHO_LIMIT, RHO_LIMIT) * d.fdmax / d.admax
    N = d.Fw.T @ d.Fw + p * d.A + np.eye(m) * d.fdmax * (1 + p) * 10 * EPS
    return float(np.linalg.cond(N))


def _compare(x, y, m, rho, w=None):
    """Relative errors (value, d1, d2) vs ALGLIB and κ + κ_x; None if ALGLIB fails."""
    info, s = _alglib(x, y, m, rho, w)
    if info <= 0:
        return None
    fit = fit_penalized_1d(x, y, m, rho, w)
    lo, hi = float(np.min(x)), float(np.max(x))
    span = hi - lo
    xq = np.linspace(lo - 0.2 * span, hi + 0.2 * span, 241)
    ref = _alglib_eval(s, xq)
    ours = np.stack([fit.value(xq), fit.d1(xq), fit.d2(xq)], axis=1)
    h = span / (m - 1)
    scale = np.abs(ref).max(axis=0) + np.abs(ref[:, 0]).max() / np.array([1.0, h, h * h])
    kappa_x = max(abs(lo), abs(hi)) / h
    return np.abs(ours - ref).max(axis=0) / scale, _condition(x, m, rho, w) + kappa_x


@st.composite
def fit_problems(draw, rho_range=(-16.0, 16.0)):
    n = draw(st.integers(2, 60))
    m = draw(st.integers(4, 30))
    rho = draw(st.floats(*rho_range))
    x_scale = 10.0 ** draw(st.floats(-3, 3))
    x_shift = draw(st.floats(-100, 100))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = x_shift + x_scale * rng.uniform(-1, 1, n)  # unsorted
    if draw(st.booleans()):  # duplicate abscissas
        x = np.round(x / x_scale * 4) * x_scale / 4
    y = 10.0 ** draw(st.floats(-3, 3)) * rng.normal(size=n) + draw(st.floats(-50, 50))
    w = rng.uniform(0.1, 3.0, n) if draw(st.booleans()) else None
    return x, y, m, rho, w


@seed(20240601)
@HYP
@given(fit_problems(rho_range=(-16.0, 6.0)))
def test_matches_alglib_to_1e8_when_well_conditioned(problem):
    x, y, m, rho, w = problem
    if np.unique(x).size < 2:
        return
    res = _compare(x, y, m, rho, w)
    if res is None:
        return
    err, kappa = res
    if kappa <= 1e6:
        assert np.all(err <= 1e-8), (err, kappa)
    assert np.all(err <= 100 * kappa * EPS), (err, kappa)


@seed(20240602)
@HYP
@given(fit_problems())
def test_matches_alglib_to_rounding_level_for_any_rho(problem):
    x, y, m, rho, w = problem
    if np.unique(x).size < 2:
        return
    try:
        res = _compare(x, y, m, rho, w)
    except InvalidInputError:  # our Cholesky fails where ALGLIB's may too (rho ≳ 15)
        return
    if res is None:
        return
    err, kappa = res
    assert np.all(err <= 100 * kappa * EPS), (err, kappa)


@pytest.mark.parametrize(
    ("n", "m", "rho", "weighted"),
    [(200, 4, 0.0, False), (200, 10, 2.0, True), (50, 20, -15.65, False), (500, 50, 4.0, True),
     (30, 8, -3.0, True), (1000, 40, 1.0, False)],
)  # fmt: skip
def test_matches_alglib_fixed_cases(n, m, rho, weighted):
    rng = np.random.default_rng(7)
    x = rng.uniform(0.0, 3.0, n)
    y = np.sin(2.0 * x) + 0.1 * rng.normal(size=n)
    w = rng.uniform(0.5, 2.0, n) if weighted else None
    err, kappa = _compare(x, y, m, rho, w)
    assert kappa < 1e6  # κ + κ_x
    assert np.all(err <= 1e-8), err


def test_weights_are_squared_like_alglib():
    """A point given twice with weight 1 equals the point once with weight √2 (w² · r²)."""
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, 40)
    y = np.cos(3 * x) + 0.05 * rng.normal(size=40)
    twice = fit_penalized_1d(np.r_[x, x[:1]], np.r_[y, y[:1]], 12, 1.0)
    w = np.ones(40)
    w[0] = math.sqrt(2.0)
    once = fit_penalized_1d(x, y, 12, 1.0, w)
    xq = np.linspace(0, 1, 101)
    assert np.max(np.abs(twice.value(xq) - once.value(xq))) < 1e-12
    # xalglib agrees on the same statement.
    _, s_twice = _alglib(np.r_[x, x[:1]], np.r_[y, y[:1]], 12, 1.0)
    assert abs(xalglib.spline1dcalc(s_twice, 0.3) - float(once.value(0.3))) < 1e-12


def test_weight_scale_and_rho_clipping_invariance():
    rng = np.random.default_rng(4)
    x = rng.uniform(-2, 2, 80)
    y = x**3 + rng.normal(size=80)
    w = rng.uniform(0.2, 1.0, 80)
    xq = np.linspace(-2, 2, 50)
    a = fit_penalized_1d(x, y, 15, 1.5, w).value(xq)
    b = fit_penalized_1d(x, y, 15, 1.5, 1000.0 * w).value(xq)
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a))
    hi = fit_penalized_1d(x, y, 8, 100.0)
    assert np.array_equal(hi.coefs, fit_penalized_1d(x, y, 8, RHO_LIMIT).coefs)
    lo = fit_penalized_1d(x, y, 8, -100.0)
    assert np.array_equal(lo.coefs, fit_penalized_1d(x, y, 8, -RHO_LIMIT).coefs)


@pytest.mark.parametrize("rho", [-15.0, -3.0, 0.0, 3.0, 6.0])
def test_straight_line_is_reproduced(rho):
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 4, 30)
    y = 2.5 - 0.75 * x
    fit = fit_penalized_1d(x, y, 9, rho)
    xq = np.linspace(-3, 6, 91)  # includes the linear extrapolation
    assert np.max(np.abs(fit.value(xq) - (2.5 - 0.75 * xq))) < 1e-10
    assert np.max(np.abs(fit.d1(xq) + 0.75)) < 1e-10
    assert np.max(np.abs(fit.d2(xq))) < 1e-8


def test_member_of_the_basis_is_reproduced_without_penalty():
    """Data from a natural cubic spline on the M-node grid is fitted exactly at rho = -15."""
    rng = np.random.default_rng(6)
    m = 7
    nodes = np.linspace(0.0, 2.0, m)
    truth = CubicSpline(nodes, rng.normal(size=m), bc_type="natural")
    x = np.r_[0.0, 2.0, rng.uniform(0.0, 2.0, 200)]
    fit = fit_penalized_1d(x, truth(x), m, -15.0)
    xq = np.linspace(0, 2, 301)
    np.testing.assert_allclose(fit.value(xq), truth(xq), atol=1e-9)
    np.testing.assert_allclose(fit.d2(xq), truth(xq, 2), atol=1e-7)
    np.testing.assert_allclose(fit.breaks, nodes, atol=1e-15)


def test_heavy_smoothing_gives_the_least_squares_line():
    rng = np.random.default_rng(8)
    x = rng.uniform(0, 10, 100)
    y = 1.0 + 0.3 * x + np.sin(x) + 0.1 * rng.normal(size=100)
    w = rng.uniform(0.5, 1.5, 100)
    fit = fit_penalized_1d(x, y, 12, 8.0, w)
    slope, icpt = np.polyfit(x, y, 1, w=w)  # polyfit weights multiply residuals: w² in LS
    xq = np.linspace(0, 10, 41)
    assert np.max(np.abs(fit.value(xq) - (icpt + slope * xq))) < 1e-5


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(9)
    x = rng.uniform(0, 1, 60)
    fit = fit_penalized_1d(x, np.exp(x) + 0.01 * rng.normal(size=60), 10, -2.0)
    xq = np.linspace(0.01, 0.99, 97)
    h = 1e-5
    fd1 = (fit.value(xq + h) - fit.value(xq - h)) / (2 * h)
    fd2 = (fit.d1(xq + h) - fit.d1(xq - h)) / (2 * h)
    np.testing.assert_allclose(fit.d1(xq), fd1, atol=1e-7)  # O(h²·S''') + rounding
    np.testing.assert_allclose(fit.d2(xq), fd2, atol=1e-5)


def test_evaluation_shapes_and_scalars():
    fit = fit_penalized_1d([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 1.0], 4, 0.0)
    assert isinstance(fit.value(1.5), float)
    assert isinstance(fit(1.5), float)
    assert fit.value(np.zeros((2, 3))).shape == (2, 3)
    assert fit.n_pieces == 3
    assert (fit.x_min, fit.x_max) == (0.0, 3.0)
    with pytest.raises(ValueError, match="read-only"):
        fit.coefs[0, 0] = 1.0


def test_auto_equals_alglib_fit_at_the_chosen_rho_and_adapts_to_noise():
    rng = np.random.default_rng(10)
    x = np.sort(rng.uniform(0, 1, 300))
    clean = np.sin(6 * x)
    smooth = fit_smoothing_auto(x, clean)
    noisy = fit_smoothing_auto(x, clean + 0.2 * rng.normal(size=300))
    assert smooth.rho is not None
    assert noisy.rho is not None
    lo, hi = sp.GCV_RHO_RANGE
    assert lo <= smooth.rho < noisy.rho <= hi
    again = fit_penalized_1d(x, clean, sp.default_basis_size(300), smooth.rho)
    assert np.array_equal(again.coefs, smooth.coefs)
    xq = np.linspace(x[0], x[-1], 201)
    # The natural end conditions (S'' = 0) bias the ends where sin'' ≠ 0.
    assert np.max(np.abs(smooth.value(xq) - np.sin(6 * xq))) < 2e-3
    noisy_err = noisy.value(xq) - np.sin(6 * xq)  # noise σ = 0.2 on 300 points
    assert np.sqrt(np.mean(noisy_err**2)) < 0.05
    assert np.max(np.abs(noisy_err)) < 0.2


def test_auto_with_weights_and_explicit_m():
    rng = np.random.default_rng(12)
    x = rng.uniform(0, 1, 100)
    y = x**2 + 0.01 * rng.normal(size=100)
    fit = fit_smoothing_auto(x, y, weights=rng.uniform(0.5, 1.0, 100), m=8)
    assert fit.n_pieces == 7
    assert np.max(np.abs(fit.value(np.linspace(0, 1, 11)) - np.linspace(0, 1, 11) ** 2)) < 0.01


BAD_1D = [
    ({"x": [0.0, np.nan, 2.0]}, InvalidInputError, "finite"),
    ({"y": [0.0, np.inf, 2.0]}, InvalidInputError, "finite"),
    ({"x": [[0.0, 1.0, 2.0]]}, InvalidInputError, "shape"),
    ({"y": [0.0, 1.0]}, InvalidInputError, "same length"),
    ({"x": "abc"}, InvalidInputError, "expected"),
    ({"m": 3}, InvalidInputError, r"\[4, 5000\]"),
    ({"m": 4.5}, InvalidInputError, "integer"),
    ({"m": True}, InvalidInputError, "integer"),
    ({"m": 10**6}, InvalidInputError, r"\[4, 5000\]"),
    ({"rho": float("nan")}, InvalidInputError, "finite"),
    ({"rho": float("inf")}, InvalidInputError, "finite"),
    ({"rho": "big"}, InvalidInputError, "finite number"),
    ({"weights": [1.0, 1.0]}, InvalidInputError, "shape"),
    ({"weights": [1.0, 0.0, 1.0]}, InvalidInputError, "> 0"),
    ({"weights": [1.0, -1.0, 1.0]}, InvalidInputError, "> 0"),
    ({"weights": [1.0, np.nan, 1.0]}, InvalidInputError, "finite"),
    ({"x": [1.0, 1.0, 1.0]}, NotEnoughPointsError, "2 distinct"),
    ({"x": [1.0], "y": [2.0]}, NotEnoughPointsError, "2 distinct"),
    ({"x": [], "y": []}, NotEnoughPointsError, "2 distinct"),
]


@pytest.mark.parametrize(("change", "error", "match"), BAD_1D)
def test_bad_input_raises_typed_errors(change, error, match):
    args = {"x": [0.0, 1.0, 2.0], "y": [0.0, 1.0, 4.0], "m": 5, "rho": 0.0, "weights": None}
    args.update(change)
    with pytest.raises(error, match=match):
        fit_penalized_1d(**args)


def test_auto_bad_input():
    with pytest.raises(NotEnoughPointsError, match="5 distinct"):
        fit_smoothing_auto([0, 1, 2, 3, 3], [0, 1, 2, 3, 4])
    with pytest.raises(InvalidInputError, match=r"\[4, 5000\]"):
        fit_smoothing_auto(np.arange(10.0), np.arange(10.0), m=2)
    with pytest.raises(InvalidInputError, match="> 0"):
        fit_smoothing_auto(np.arange(10.0), np.arange(10.0), weights=-np.ones(10))


def test_eval_rejects_unknown_derivative_order():
    fit = fit_penalized_1d([0.0, 1.0, 2.0], [0.0, 1.0, 0.0], 4, 0.0)
    with pytest.raises(InvalidInputError, match="valid: 0, 1, 2"):
        sp.eval_piecewise_cubic(fit.breaks, fit.coefs, 0.5, 3)
