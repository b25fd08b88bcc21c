"""The compiled damped 3×3 solves against numpy's general solver."""

from __future__ import annotations

import numpy as np
import pytest

from services.small_linalg import damped_solve, damped_solve_of

SEED = 7


@pytest.mark.parametrize("n", [3, 6, 7])
def test_damped_solve_matches_numpy_to_the_conditioning(n: int) -> None:
    # Cholesky against LU, both float64: they differ by round-off times the condition
    # number, so the bound is 1e-15 · cond(A), relative to the solution (seed 7).
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        J = rng.normal(scale=0.3, size=(3, n))
        damping = 10.0 ** rng.uniform(-8, -2)
        A = J @ J.T + damping * np.eye(3)
        b = rng.normal(size=3)
        want = np.linalg.solve(A, b)
        got = damped_solve(J, damping, b)
        assert np.abs(got - want).max() <= 1e-15 * np.linalg.cond(A) * np.abs(want).max()
        r = rng.normal(size=n)
        want_f = np.linalg.solve(A, J @ r)
        got_f = damped_solve_of(J, damping, r)
        assert np.abs(got_f - want_f).max() <= 1e-15 * np.linalg.cond(A) * np.abs(want_f).max()


def test_a_singular_jacobian_is_solved_by_the_damping_alone() -> None:
    J = np.zeros((3, 7))
    J[0, 0] = 1.0  # rank 1: only λ keeps the Gram matrix invertible
    got = damped_solve(J, 1e-6, np.ones(3))
    np.testing.assert_allclose(got, [1 / (1 + 1e-6), 1e6, 1e6], rtol=1e-12)


def test_near_a_singularity_the_residual_stays_within_the_conditioning() -> None:
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        J = rng.normal(size=(3, 2)) @ rng.normal(size=(2, 7))  # rank 2
        A = J @ J.T + 1e-6 * np.eye(3)
        b = rng.normal(size=3)
        x = damped_solve(J, 1e-6, b)
        # A x = b to the conditioning of A (cond ~1e6 here), relative to ‖A‖ ‖x‖.
        residual = np.abs(A @ x - b).max()
        assert residual <= 1e-16 * np.linalg.cond(A) * 1e3 * np.abs(A).max() * np.abs(x).max()


def test_a_matrix_that_is_not_positive_definite_gives_nan_not_a_wrong_number() -> None:
    # A negative damping can make J Jᵀ + λ I indefinite: the callers' finite checks must
    # see it, so the factorisation has to fail loudly (NaN) rather than return a value.
    J = np.zeros((3, 3))
    x = damped_solve(J, -1.0, np.ones(3))
    assert not np.isfinite(x).all()
