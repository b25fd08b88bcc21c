"""The compiled log₃(Rᵀ R_target) against pinocchio's log3, near 0, generic and near π."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.rotation_log import relative_log3

SEED = 7
# Absolute, in [rad]. Over 20 000 random cases per range (seed 0): ≤ 7e-16 below 1e-3
# rad, ≤ 1.5e-12 up to π − 2e-2 (θ / sin θ amplifies round-off as sin θ falls), ≤ 4.7e-11
# against pinocchio within 1e-2 of π (two formulas, both losing digits there) while
# exp(log) gives the rotation back to ≤ 1.7e-15.
TOL_RAD = 1e-11
TOL_NEAR_PI_RAD = 1e-9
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
    "angles",
    [
        np.logspace(-12, -3, 40),  # the series branch and its switch-over
        np.linspace(1e-3, np.pi - 2e-2, 200),  # generic
    ],
)
def test_equals_pinocchio_log3(angles: np.ndarray) -> None:
    rng = np.random.default_rng(SEED)
    for angle in angles:
        R = _random_rotation(rng)
        R_target = R @ _with_angle(rng, float(angle))
        got, theta = _log(R, R_target)
        want = pin.log3(R.T @ R_target)
        np.testing.assert_allclose(got, want, rtol=0.0, atol=TOL_RAD)
        assert abs(theta - np.linalg.norm(want)) <= TOL_RAD


def test_near_pi_gives_the_rotation_back() -> None:
    # Near π the axis sign flips with round-off, and both signs are the same rotation:
    # the check is that exp(log) is the relative rotation, and that it agrees with pinocchio.
    rng = np.random.default_rng(SEED)
    for gap in np.concatenate([np.logspace(-9, -2, 30), [0.0]]):
        R = _random_rotation(rng)
        E = _with_angle(rng, np.pi - float(gap))
        got, theta = _log(R, R @ E)
        np.testing.assert_allclose(pin.exp3(got), E, rtol=0.0, atol=TOL_EXP)
        assert abs(theta - (np.pi - gap)) <= TOL_NEAR_PI_RAD
        if gap > 1e-6:  # a well-defined axis: the same vector as pinocchio's
            np.testing.assert_allclose(got, pin.log3(E), rtol=0.0, atol=TOL_NEAR_PI_RAD)
