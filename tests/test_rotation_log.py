"""The compiled log₃(Rᵀ R_target) against pinocchio's log3, near 0, generic and near π."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.rotation_log import relative_log3

SEED = 7
# Absolute, in [rad]; measured over 20 000 random cases per range (seed 0): ≤ 6.4e-16 below
# 1e-3 rad (the series branch and its switch-over), ≤ 2.7e-15 up to 2.5 rad, and from there
# to π pinocchio's own log3 loses digits (it differs from ours by ≤ 5.1e-11) while
# exp(log) gives the rotation back to ≤ 1.9e-15.
TOL_SMALL_RAD = 2e-15
TOL_RAD = 1e-14
TOL_VS_PINOCCHIO_NEAR_PI_RAD = 1e-9
TOL_EXP = 1e-14


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return pin.exp3(rng.uniform(-np.pi, np.pi, 3))


def _with_angle(rng: np.random.Generator, angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return pin.exp3(angle * axis / np.linalg.norm(axis))


def _log(R: np.ndarray, R_target: np.ndarray) -> tuple[np.ndarray, float]:
    out = np.empty(3)
    theta = relative_log3(np.ascontiguousarray(R), np.ascontiguousarray(R_target), out)
    return out, theta


@pytest.mark.parametrize(
    ("angles", "tol"),
    [
        (np.logspace(-12, -3, 40), TOL_SMALL_RAD),  # the series branch and its switch-over
        (np.linspace(1e-3, 2.5, 200), TOL_RAD),  # the skew part's branch
    ],
)
def test_equals_pinocchio_log3(angles: np.ndarray, tol: float) -> None:
    rng = np.random.default_rng(SEED)
    for angle in angles:
        R = _random_rotation(rng)
        R_target = R @ _with_angle(rng, float(angle))
        got, theta = _log(R, R_target)
        want = pin.log3(R.T @ R_target)
        np.testing.assert_allclose(got, want, rtol=0.0, atol=tol)
        assert abs(theta - np.linalg.norm(want)) <= tol


def test_the_identity_has_a_zero_log_exactly() -> None:
    got, theta = _log(np.eye(3), np.eye(3))
    assert theta == 0.0 and np.array_equal(got, np.zeros(3))


def test_towards_pi_gives_the_rotation_back() -> None:
    # From 2.5 rad the axis comes from the symmetric part; at π its sign flips with
    # round-off, and both signs are the same rotation: exp(log) must be the relative
    # rotation, and agree with pinocchio within pinocchio's own precision there.
    rng = np.random.default_rng(SEED)
    gaps = np.concatenate([np.linspace(np.pi - 2.5, 1e-2, 50), np.logspace(-9, -2, 30), [0.0]])
    for gap in gaps:
        R = _random_rotation(rng)
        E = _with_angle(rng, np.pi - float(gap))
        got, theta = _log(R, R @ E)
        np.testing.assert_allclose(pin.exp3(got), E, rtol=0.0, atol=TOL_EXP)
        assert abs(theta - (np.pi - gap)) <= TOL_VS_PINOCCHIO_NEAR_PI_RAD
        if gap > 1e-6:  # a well-defined axis: the same vector as pinocchio's
            np.testing.assert_allclose(
                got, pin.log3(E), rtol=0.0, atol=TOL_VS_PINOCCHIO_NEAR_PI_RAD
            )
