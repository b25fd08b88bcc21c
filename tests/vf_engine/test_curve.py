"""Fixture curve fitting: known shapes, ALGLIB per coordinate, derivatives, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from services.vf_engine.curve import DEFAULT_DEDUP_TOL_M, Curve, fit_curve
from services.vf_engine.errors import (
    DegenerateGeometryError,
    InvalidInputError,
    NotEnoughPointsError,
)
from services.vf_engine.spline import default_basis_size

xalglib = pytest.importorskip("xalglib.xalglib")

R_M = 0.03  # arc radius [m]


def _arc(n: int, noise_m: float = 0.0, seed_: int = 0) -> np.ndarray:
    t = np.linspace(0.0, np.pi, n)
    pts = np.stack([R_M * np.cos(t), R_M * np.sin(t), np.zeros(n)], axis=1)
    return pts + np.random.default_rng(seed_).normal(scale=noise_m, size=pts.shape)


def test_straight_segment_is_reproduced_with_uneven_spacing():
    rng = np.random.default_rng(1)
    direction = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    start = np.array([0.01, 0.02, 0.03])
    pts = start + 0.08 * np.sort(rng.uniform(0, 1, 30))[:, None] * direction
    curve = fit_curve(pts, rho=3.0)
    s = np.linspace(0, 1, 101)
    p = curve.position(s)
    along = (p - start) @ direction
    assert np.max(np.abs(p - (start + along[:, None] * direction))) < 1e-12  # on the line
    np.testing.assert_allclose(curve.position(0.0), pts[0], atol=1e-12)
    np.testing.assert_allclose(curve.position(1.0), pts[-1], atol=1e-12)
    assert abs(curve.length - np.linalg.norm(pts[-1] - pts[0])) < 1e-12
    assert np.max(np.abs(curve.d2(s))) < 1e-9


def test_arc_is_reproduced():
    curve = fit_curve(_arc(200), m=50, rho=-6.0)
    p = curve.position(np.linspace(0, 1, 2001))
    # Natural end conditions (Γ'' = 0 at the ends) bend the ends by a few µm at M = 50.
    assert np.max(np.abs(np.linalg.norm(p[:, :2], axis=1) - R_M)) < 5e-6
    assert np.max(np.abs(p[:, 2])) < 1e-15
    assert abs(curve.length - np.pi * R_M) < 1e-7
    # Chord-length parameterisation of evenly spaced points: |Γ'| ≈ length.
    speed = np.linalg.norm(curve.d1(np.linspace(0.1, 0.9, 50)), axis=1)
    np.testing.assert_allclose(speed, curve.length, rtol=1e-3)


def test_noisy_arc_default_and_auto_smoothing():
    pts = _arc(300, noise_m=2e-4, seed_=2)
    for curve in (fit_curve(pts), fit_curve(pts, smoothing="auto")):
        p = curve.position(np.linspace(0, 1, 1001))
        dev = np.abs(np.linalg.norm(p[:, :2], axis=1) - R_M)
        assert np.max(dev) < 3e-4  # below 1.5 σ of the 0.2 mm noise
    auto = fit_curve(pts, smoothing="auto")
    assert auto.rho is not None
    assert auto.m == default_basis_size(300)


def test_each_coordinate_matches_alglib():
    """Γ_k(s) = ALGLIB spline1dfitpenalized(s_i, y_ik, M, rho) on the chord parameters."""
    pts = _arc(120, noise_m=1e-4, seed_=3) + np.array([0.1, -0.2, 0.05])
    curve = fit_curve(pts, m=20, rho=1.0)
    s = np.linspace(0, 1, 301)
    p, d1, d2 = curve.position(s), curve.d1(s), curve.d2(s)
    for k in range(3):
        info, spl, _ = xalglib.spline1dfitpenalized(
            curve.params.tolist(), curve.points[:, k].tolist(), 20, 1.0
        )
        assert info > 0
        ref = np.array([xalglib.spline1ddiff(spl, float(q)) for q in s])
        np.testing.assert_allclose(p[:, k], ref[:, 0], atol=1e-8 * np.abs(ref[:, 0]).max())
        np.testing.assert_allclose(d1[:, k], ref[:, 1], atol=1e-8 * np.abs(ref[:, 1]).max())
        np.testing.assert_allclose(d2[:, k], ref[:, 2], atol=1e-8 * np.abs(ref[:, 2]).max())


@seed(424242)
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(5, 200))
def test_derivatives_match_finite_differences(rng_seed, n):
    rng = np.random.default_rng(rng_seed)
    pts = np.cumsum(rng.normal(scale=0.005, size=(n, 3)), axis=0)
    curve = fit_curve(pts)
    s = np.linspace(0.02, 0.98, 49) + 1.3e-3  # off the breaks, where the 3rd derivative jumps
    h = 1e-6
    scale = float(np.max(np.abs(curve.coefs[:, 1]))) + 1e-9
    fd1 = (curve.position(s + h) - curve.position(s - h)) / (2 * h)
    fd2 = (curve.d1(s + h) - curve.d1(s - h)) / (2 * h)
    # Central differences: truncation ~h²·|Γ'''|, rounding ~eps·|Γ|/h; both ≪ these bounds.
    np.testing.assert_allclose(curve.d1(s), fd1, atol=1e-6 * scale)
    np.testing.assert_allclose(
        curve.d2(s), fd2, atol=1e-6 * float(np.max(np.abs(curve.coefs[:, 2]))) + 1e-6
    )


def test_shapes_clamping_and_immutability():
    curve = fit_curve(_arc(40))
    assert curve.position(0.5).shape == (3,)
    assert curve.d1(np.array([0.1, 0.2])).shape == (2, 3)
    assert curve.d2([0.1, 0.2, 0.3]).shape == (3, 3)
    np.testing.assert_array_equal(curve.position(-1.0), curve.position(0.0))
    np.testing.assert_array_equal(curve.position(2.0), curve.position(1.0))
    assert curve.breaks[0] == 0.0
    assert curve.breaks[-1] == 1.0
    assert curve.coefs.shape == (curve.n_pieces, 4, 3)
    assert curve.params[0] == 0.0
    assert curve.params[-1] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        curve.points[0, 0] = 1.0
    # One shared grid: all coordinates from one polynomial evaluation of (P, 4, 3).
    assert isinstance(curve, Curve)


def test_dedup_drops_points_close_to_the_previous_kept_one():
    base = _arc(30)
    jitter = base + 1e-3 * DEFAULT_DEDUP_TOL_M  # duplicates well inside the tolerance
    pts = np.empty((60, 3))
    pts[0::2], pts[1::2] = base, jitter
    curve = fit_curve(pts)
    np.testing.assert_array_equal(curve.points, base)
    ref = fit_curve(base)
    np.testing.assert_allclose(curve.coefs, ref.coefs, atol=1e-15)
    # A creeping chain: steps of 0.4 tol keep every third point (distance to the kept one).
    chain = np.zeros((10, 3))
    chain[:, 0] = 0.4 * 1e-3 * np.arange(10)
    kept = fit_curve(chain, dedup_tol_m=1e-3).points
    np.testing.assert_allclose(kept[:, 0], 0.4e-3 * np.array([0, 3, 6, 9]), atol=1e-15)


def test_default_basis_size():
    assert default_basis_size(2) == 4
    assert default_basis_size(30) == 10
    assert default_basis_size(10_000) == 50
    assert fit_curve(_arc(60)).m == 20


def test_two_points_make_a_segment():
    curve = fit_curve([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]])
    np.testing.assert_allclose(curve.position(0.25), [0.0, 0.025, 0.0], atol=1e-15)
    assert abs(curve.length - 0.1) < 1e-15


BAD_CURVES = [
    ({"points": np.zeros((5, 2))}, InvalidInputError, r"shape \(N, 3\)"),
    ({"points": [[0, 0, np.nan], [1, 0, 0]]}, InvalidInputError, "finite"),
    ({"points": [[0.0, 0.0, 0.0]]}, NotEnoughPointsError, "at least 2"),
    ({"points": np.ones((10, 3))}, DegenerateGeometryError, "within dedup_tol_m"),
    ({"points": np.ones((10, 3)) + 1e-6 * np.arange(10)[:, None]}, DegenerateGeometryError,
     "within dedup_tol_m"),
    ({"points": np.arange(12.0).reshape(4, 3), "smoothing": "auto"}, NotEnoughPointsError,
     "at least 5"),
    ({"points": np.r_[np.zeros((8, 3)), np.ones((1, 3)), 2 * np.ones((1, 3))],
      "smoothing": "auto"}, NotEnoughPointsError, "only 3 of 10"),
    ({"smoothing": "spline"}, InvalidInputError, "valid: 'alglib', 'auto'"),
    ({"dedup_tol_m": 0.0}, InvalidInputError, r"\[1e-12, 1\]"),
    ({"dedup_tol_m": float("nan")}, InvalidInputError, r"\[1e-12, 1\]"),
    ({"dedup_tol_m": "x"}, InvalidInputError, "number"),
    ({"m": 2}, InvalidInputError, r"\[4, 5000\]"),
    ({"m": 7.0}, InvalidInputError, "integer"),
    ({"rho": float("inf")}, InvalidInputError, "finite"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "error", "match"), BAD_CURVES)
def test_bad_input_raises_typed_errors(change, error, match):
    args = {"points": _arc(20)}
    args.update(change)
    with pytest.raises(error, match=match):
        fit_curve(**args)


def test_bad_evaluation_and_query_input():
    curve = fit_curve(_arc(20))
    with pytest.raises(InvalidInputError, match="finite"):
        curve.position(np.nan)
    with pytest.raises(InvalidInputError, match="shape"):
        curve.d1(np.zeros((2, 2)))
    with pytest.raises(InvalidInputError, match="shape"):
        curve.nearest([0.0, 0.0])
    with pytest.raises(InvalidInputError, match="finite"):
        curve.nearest([0.0, np.inf, 0.0])
    with pytest.raises(InvalidInputError, match="finite"):
        curve.nearest([0.0, 0.0, 0.0], s0=float("nan"))
    with pytest.raises(InvalidInputError, match="NearestPoint"):
        curve.nearest([0.0, 0.0, 0.0], s0="start")  # type: ignore[arg-type]
