"""Compiled (numba) damped least squares with a 3-row Jacobian, for the 1 kHz cores.

The master's impedance law and observer and the PSM's IK each solve
(J Jᵀ + λ I) x = b with J (3, n) at every tick. Through numpy each small product or
solve costs ~1–8 µs, nearly all of it dispatch; compiled loops do the arithmetic in a
fraction of that. The matrix is symmetric positive definite for λ > 0, so a 3×3 Cholesky
solves it, in plain loops (they also compile in a fraction of the time numba's
``np.linalg`` takes). Compiled on first use and cached (:mod:`services.compiled`).
"""

from __future__ import annotations

import math

import numpy as np

from services.compiled import kernel


@kernel
def norm3(v):  # type: ignore[no-untyped-def]
    """‖v‖ of a (3,) vector."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@kernel
def gram3(X, damping, A):  # type: ignore[no-untyped-def]
    """A (3, 3) ← ``X`` Xᵀ + ``damping`` I, for X (3, n)."""
    n = X.shape[1]
    for i in range(3):
        for k in range(i + 1):
            acc = 0.0
            for j in range(n):
                acc += X[i, j] * X[k, j]
            A[i, k] = acc
            A[k, i] = acc
        A[i, i] += damping


@kernel
def cholesky3(A, L):  # type: ignore[no-untyped-def]
    """L (3, 3) ← the lower factor of ``A`` (3, 3) = L Lᵀ, symmetric positive definite.

    Only the lower triangle of L is written. A matrix that is not positive definite
    gives NaN (the square root of a negative number), which the callers' finite checks
    catch, or, with an exactly zero pivot, raises ZeroDivisionError; J Jᵀ + λ I with
    λ > 0 is positive definite, its pivots at least √λ."""
    L[0, 0] = math.sqrt(A[0, 0])
    L[1, 0] = A[1, 0] / L[0, 0]
    L[2, 0] = A[2, 0] / L[0, 0]
    L[1, 1] = math.sqrt(A[1, 1] - L[1, 0] * L[1, 0])
    L[2, 1] = (A[2, 1] - L[2, 0] * L[1, 0]) / L[1, 1]
    L[2, 2] = math.sqrt(A[2, 2] - L[2, 0] * L[2, 0] - L[2, 1] * L[2, 1])


@kernel
def cho_solve3(L, b, x):  # type: ignore[no-untyped-def]
    """x (3,) ← the solution of L Lᵀ x = ``b`` (3,) (``x`` may be ``b``)."""
    y0 = b[0] / L[0, 0]
    y1 = (b[1] - L[1, 0] * y0) / L[1, 1]
    y2 = (b[2] - L[2, 0] * y0 - L[2, 1] * y1) / L[2, 2]
    x[2] = y2 / L[2, 2]
    x[1] = (y1 - L[2, 1] * x[2]) / L[1, 1]
    x[0] = (y0 - L[1, 0] * x[1] - L[2, 0] * x[2]) / L[0, 0]


@kernel
def damped_solve(J, damping, b):  # type: ignore[no-untyped-def]
    """x (3,) with (``J`` Jᵀ + ``damping`` I) x = ``b`` (3,), for J (3, n), λ > 0."""
    A = np.empty((3, 3))
    L = np.empty((3, 3))
    gram3(J, damping, A)
    cholesky3(A, L)
    x = np.empty(3)
    cho_solve3(L, b, x)
    return x


@kernel
def damped_solve_of(J, damping, r):  # type: ignore[no-untyped-def]
    """f (3,) with (``J`` Jᵀ + ``damping`` I) f = J ``r``, for J (3, n), r (n,): the damped
    least-squares solution of Jᵀ f = r (a Cartesian force from joint torques)."""
    n = J.shape[1]
    b = np.zeros(3)
    for i in range(3):
        for j in range(n):
            b[i] += J[i, j] * r[j]
    return damped_solve(J, damping, b)
