"""Nearest point on the curve vs a brute-force global minimum, to 1e-9 m.

The reference samples Γ densely (4001 values of s), then polishes every sampled local
minimum of the distance with bounded Brent (xatol 1e-13 in s) and compares with both end
points; its own error is far below 1e-12 m for these curves (≤ 50 pieces, ≥ 80 samples
per piece).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from services.vf_engine.curve import Curve, fit_curve
from services.vf_engine.nearest import NearestPoint, NearestSolver

TOL_M = 1e-9
_S = np.linspace(0.0, 1.0, 4001)


def brute_distance(curve: Curve, x: np.ndarray) -> float:
    d2 = np.sum((curve.position(_S) - x) ** 2, axis=1)
    left = np.r_[True, d2[1:] <= d2[:-1]]
    right = np.r_[d2[:-1] <= d2[1:], True]
    best = float(np.sqrt(min(d2[0], d2[-1])))
    for i in np.flatnonzero(left & right):
        lo, hi = _S[max(i - 1, 0)], _S[min(i + 1, _S.size - 1)]
        res = minimize_scalar(
            lambda t: float(np.sum((curve.position(t) - x) ** 2)),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-13},
        )
        best = min(best, float(np.sqrt(min(res.fun, d2[i]))))
    return best


def check(curve: Curve, x: np.ndarray, res: NearestPoint, ref: float | None = None) -> None:
    ref = brute_distance(curve, x) if ref is None else ref
    assert abs(res.distance_m - ref) <= TOL_M, (res, ref)
    assert 0.0 <= res.s <= 1.0
    np.testing.assert_allclose(res.point, curve.position(res.s), atol=1e-15)
    assert abs(np.linalg.norm(x - res.point) - res.distance_m) < 1e-15


def _u_curve() -> Curve:
    """A U in the xy-plane, mirror-symmetric about x = 0: x = 0 is its medial axis."""
    t = np.linspace(-1.0, 1.0, 81)
    pts = np.stack([0.02 * t, 0.04 * t**2, np.zeros_like(t)], axis=1)
    return fit_curve(pts, m=30, rho=-3.0)


@st.composite
def curves(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(5, 120))
    pts = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    if draw(st.booleans()):
        return fit_curve(pts, smoothing="auto")
    return fit_curve(pts, m=draw(st.none() | st.integers(4, 50)), rho=draw(st.floats(-6, 4)))


@seed(777)
@settings(max_examples=40, deadline=None)
@given(curves(), st.integers(0, 2**32 - 1))
def test_random_curves_and_points_match_brute_force(curve, rng_seed):
    rng = np.random.default_rng(rng_seed)
    lo, hi = curve.points.min(axis=0), curve.points.max(axis=0)
    queries = [
        rng.uniform(lo - 0.01, hi + 0.01),  # around the curve
        curve.position(rng.uniform()) + rng.normal(scale=0.002, size=3),  # close
        rng.normal(size=3),  # far (~1 m)
        0.5 * (curve.position(rng.uniform()) + curve.position(rng.uniform())),  # between
    ]
    for x in queries:
        ref = brute_distance(curve, x)
        check(curve, x, curve.nearest(x), ref)
        check(curve, x, curve.nearest(x, s0=float(rng.uniform())), ref)  # any warm start


@pytest.mark.parametrize("offset_m", [0.0, 1e-12, -1e-9, 1e-7, -1e-4, 3e-3])
@pytest.mark.parametrize("height_m", [0.005, 0.02, 0.06, 0.2])
def test_medial_axis_of_a_symmetric_curve(offset_m, height_m):
    curve = _u_curve()
    x = np.array([offset_m, height_m, 0.001])
    ref = brute_distance(curve, x)
    for s0 in (None, 0.0, 0.05, 0.5, 0.95, 1.0):
        check(curve, x, curve.nearest(x, s0=s0), ref)


def test_tracking_across_the_medial_axis():
    curve = _u_curve()
    prev = curve.nearest(np.array([-0.01, 0.03, 0.0]))
    for xi in np.linspace(-0.01, 0.01, 81):  # crosses x = 0 (equidistant branches)
        x = np.array([xi, 0.03, 0.0])
        prev = curve.nearest(x, s0=prev)
        check(curve, x, prev)


def test_circle_centre_and_near_it():
    t = np.linspace(0.0, 1.9 * np.pi, 120)
    pts = np.stack([0.02 * np.cos(t), 0.02 * np.sin(t), np.zeros_like(t)], axis=1)
    curve = fit_curve(pts, m=40, rho=-4.0)
    for x in ([0.0, 0.0, 0.0], [1e-6, -1e-6, 0.0], [0.0, 0.0, 0.05], [0.019, 0.0, 0.0]):
        x = np.asarray(x)
        ref = brute_distance(curve, x)
        check(curve, x, curve.nearest(x), ref)
        check(curve, x, curve.nearest(x, s0=0.3), ref)


@pytest.mark.parametrize("end", [0.0, 1.0])
def test_points_beyond_the_ends(end):
    curve = _u_curve()
    p_end = curve.position(end)
    tangent = curve.d1(end) / np.linalg.norm(curve.d1(end))
    outward = tangent if end == 1.0 else -tangent
    normal = np.array([0.0, 0.0, 1.0])
    for dist in (1e-6, 1e-3, 0.05, 5.0):
        x = p_end + dist * outward + 0.3 * dist * normal
        for s0 in (None, 0.5, 1.0 - end):
            res = curve.nearest(x, s0=s0)
            assert res.s == end
            assert abs(res.distance_m - np.linalg.norm(x - p_end)) < 1e-15


def test_wrong_stale_and_foreign_warm_starts():
    curve = _u_curve()
    other = fit_curve(np.stack([np.linspace(0, 0.1, 20), np.zeros(20), np.zeros(20)], 1))
    x = np.array([0.015, 0.02, 0.0])  # nearest point on the right branch
    ref = brute_distance(curve, x)
    left = curve.nearest(np.array([-0.015, 0.02, 0.0]))  # certified, but for another x
    check(curve, x, curve.nearest(x, s0=left), ref)
    check(curve, x, curve.nearest(x, s0=0.1), ref)  # a local minimum on the wrong branch
    check(curve, x, curve.nearest(x, s0=other.nearest(x)), ref)  # certificate of another curve


def test_tracking_reuses_the_certificate_and_stays_exact():
    curve = fit_curve(
        np.stack([np.linspace(0, 0.1, 100), 0.01 * np.sin(np.linspace(0, 6, 100)),
                  np.zeros(100)], axis=1)
    )  # fmt: skip
    rng = np.random.default_rng(99)
    x = curve.position(0.3) + np.array([0.0, 0.003, 0.002])
    prev = curve.nearest(x)
    reused = 0
    for k in range(300):
        x = x + np.array([2e-4, 0.0, 0.0]) + rng.normal(scale=5e-5, size=3)
        res = curve.nearest(x, s0=prev)
        reused += res.certificate is not None and res.certificate is prev.certificate
        prev = res
        if k % 10 == 0:
            check(curve, x, res)
    assert reused > 200  # the cheap path really is the common one


def test_straight_curves_have_degenerate_quintics():
    for curve in (
        fit_curve([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]),
        fit_curve(np.stack([np.linspace(0, 0.1, 30), np.zeros(30), np.zeros(30)], 1)),
    ):
        for x in ([0.05, 0.01, 0.0], [-0.01, 0.01, 0.0], [0.2, -0.3, 0.1]):
            x = np.asarray(x)
            check(curve, x, curve.nearest(x))
            check(curve, x, curve.nearest(x, s0=0.9))


def test_zero_speed_point_falls_back_safely():
    """Γ(s) = (s³, 0, 0) has Γ'(0) = 0: Newton cannot step there, the global search can."""
    coefs = np.zeros((1, 4, 3))
    coefs[0, 3, 0] = 1.0
    solver = NearestSolver(np.array([0.0, 1.0]), coefs)
    res = solver.nearest(np.array([-1.0, 0.0, 0.0]), s0=0.0)
    assert res.s == 0.0
    assert abs(res.distance_m - 1.0) < 1e-15
    res = solver.nearest(np.array([0.125, 1.0, 0.0]))
    assert abs(res.s - 0.5) < 1e-9
    assert abs(res.distance_m - 1.0) < 1e-15


def test_result_is_frozen():
    res = _u_curve().nearest([0.0, 0.01, 0.0])
    assert res.point.shape == (3,)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.s = 0.5  # type: ignore[misc]


@seed(778)
@settings(max_examples=25, deadline=None)
@given(curves(), st.integers(0, 2**32 - 1))
def test_exhaustive_search_alone_matches_brute_force(curve, rng_seed):
    """With every certificate refused, each query takes the quintic-root search."""
    solver = curve._solver
    original = NearestSolver._certify
    solver._certify = lambda *args: None  # instance attribute: this solver only
    try:
        rng = np.random.default_rng(rng_seed)
        for x in (rng.normal(scale=0.05, size=3), curve.position(rng.uniform()) + 0.003):
            check(curve, x, curve.nearest(x))
            check(curve, x, curve.nearest(x, s0=float(rng.uniform())))
    finally:
        del solver._certify
    assert NearestSolver._certify is original
