"""The closed-form damped Gram inverse against numpy's general inverse."""

from __future__ import annotations

import numpy as np
import pytest

from services.master.linalg3 import damped_gram_inverse

SEED = 7
RTOL = 1e-12  # relative, per entry scale: closed form vs LU, both in float64


@pytest.mark.parametrize("n", [3, 6, 7])
def test_damped_gram_inverse_matches_numpy(n: int) -> None:
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        J = rng.normal(scale=0.3, size=(3, n))
        damping = 10.0 ** rng.uniform(-8, -2)
        expected = np.linalg.inv(J @ J.T + damping * np.eye(3))
        got = damped_gram_inverse(J, damping)
        scale = np.abs(expected).max()
        assert np.abs(got - expected).max() <= RTOL * scale * np.linalg.cond(J @ J.T)


def test_damped_gram_inverse_of_a_singular_jacobian_is_the_damped_one() -> None:
    J = np.zeros((3, 7))
    J[0, 0] = 1.0  # rank 1: only λ keeps the Gram matrix invertible
    got = damped_gram_inverse(J, 1e-6)
    np.testing.assert_allclose(got, np.diag([1 / (1 + 1e-6), 1e6, 1e6]), rtol=1e-12)


def test_near_a_singularity_it_stays_an_inverse_to_the_damped_conditioning() -> None:
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        U = rng.normal(size=(3, 2))
        J = U @ rng.normal(size=(2, 7))  # rank 2: only λ keeps J Jᵀ + λ I invertible
        A = J @ J.T + 1e-6 * np.eye(3)
        got = damped_gram_inverse(J, 1e-6)
        # A · A⁻¹ = I to the conditioning of A (cond ~1e6 here): 1e-6 relative to it.
        residual = np.abs(A @ got - np.eye(3)).max()
        assert residual <= 1e-16 * np.linalg.cond(A) * 1e3
