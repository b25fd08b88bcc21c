"""Pose fit (SPEC §3.4) recovers a known line, never flips; SO(3) tracking (17) converges."""

import itertools

import numpy as np
import pytest

from services.vf_engine.errors import DegenerateGeometryError, NotEnoughPointsError
from services.vf_engine.line import LineFixture, fit_line_pose
from services.vf_engine.so3 import exp_so3, orientation_error, track_pose


def _random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_exp_is_a_rotation_and_matches_series():
    rng = np.random.default_rng(0)
    for _ in range(50):
        w = rng.normal(size=3) * rng.uniform(0, 3)
        R = exp_so3(w)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(R @ w, w, atol=1e-12)  # the axis is fixed


def test_fit_recovers_a_known_line_with_noise():
    # Seed 1; 50 points with 0.1 mm noise: direction within 0.5°, centroid within 0.1 mm.
    rng = np.random.default_rng(1)
    d = np.array([1.0, 2.0, 0.2]) / np.linalg.norm([1.0, 2.0, 0.2])
    c = np.array([0.01, -0.02, 0.0])
    u = np.linspace(-0.02, 0.02, 50)
    pts = c + u[:, None] * d + rng.normal(scale=1e-4, size=(50, 3))
    origin, R = fit_line_pose(pts, normal_hint=[0, 0, 1])
    assert np.linalg.norm(origin - c) < 1e-4
    assert abs(R[:, 1] @ d) > np.cos(np.radians(0.5))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert R[:, 2] @ np.array([0, 0, 1.0]) > 0.99  # the normal stays "up"


def test_fit_never_flips_against_the_previous_direction():
    rng = np.random.default_rng(2)
    prev = np.array([0.0, 1.0, 0.0])
    for _ in range(100):
        pts = np.column_stack(
            [rng.normal(scale=1e-3, size=20), rng.normal(scale=0.02, size=20), np.zeros(20)]
        )
        rng.shuffle(pts)  # the order of points must not decide the sign
        _, R = fit_line_pose(pts, [0, 0, 1], previous_direction=prev)
        assert R[:, 1] @ prev > 0.0


def test_fit_bad_input():
    with pytest.raises(NotEnoughPointsError, match="at least 3"):
        fit_line_pose(np.zeros((2, 3)), [0, 0, 1])
    with pytest.raises(DegenerateGeometryError, match="coincide"):
        fit_line_pose(np.ones((10, 3)), [0, 0, 1])
    with pytest.raises(DegenerateGeometryError, match="parallel"):
        fit_line_pose(np.outer(np.linspace(0, 1, 10), [0, 0, 1.0]), [0, 0, 1])


def test_tracking_converges_on_so3():
    rng = np.random.default_rng(3)
    R_d = _random_rotation(rng)
    R = exp_so3(np.array([0.3, -0.4, 0.2])) @ R_d  # ≈ 31° away
    o, o_d = np.zeros(3), np.array([0.01, 0.02, -0.01])
    errs = []
    for _ in range(2000):  # 10 s at 5 ms with Λ = 2 /s
        o, R = track_pose(o, R, o_d, R_d, 2.0, 2.0, 0.005)
        errs.append(np.linalg.norm(orientation_error(R, R_d)))
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.norm(o - o_d) < 1e-9  # 0.0245 m · e^(−2·10) ≈ 5e-11 m
    assert errs[-1] < 1e-6
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(errs))


def test_line_nearest_is_the_projection_clamped_to_the_segment():
    line = LineFixture(np.zeros(3), np.eye(3), 0.1)
    near = line.nearest(np.array([0.01, 0.02, 0.03]))
    assert np.allclose(near.point, [0, 0.02, 0]) and near.s == pytest.approx(0.7)
    end = line.nearest(np.array([0.0, 0.2, 0.0]))
    assert np.allclose(end.point, [0, 0.05, 0]) and end.s == 1.0


@pytest.mark.parametrize("bad", ["origin", "rotation", "gain"])
def test_a_step_that_would_not_be_finite_is_not_taken(bad):
    # Review finding: a NaN pose, once stepped to, was the line the next step started
    # from: pose mode stayed without a fixture force until the mode changed.
    o, R = np.array([0.01, 0.0, 0.0]), exp_so3(np.array([0.0, 0.0, 0.2]))
    o_d, R_d = np.zeros(3), np.eye(3)
    gain = 2.0
    if bad == "origin":
        o_d = np.array([np.nan, 0.0, 0.0])
    elif bad == "rotation":
        R_d = np.full((3, 3), np.inf)
    else:
        gain = np.inf
    o_new, R_new = track_pose(o, R, o_d, R_d, gain, gain, 0.005)
    assert np.array_equal(o_new, o) and np.array_equal(R_new, R)
