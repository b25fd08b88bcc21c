"""ALGLIB's penalised-spline basis: natural cubic cardinal splines on [-1, 1] (SPEC §3.1).

The basis is M natural cubic cardinal splines on the equidistant grid
t_j = 2j/(M-1) - 1, so a fit with coefficients c is the natural cubic spline through
(t_j, c_j). This module builds everything a fit needs besides the ordinates: the operator
from node values to second derivatives, the penalty matrix ∫ S''², and the weighted
design matrix of the data mapped to t ∈ [-1, 1] as ALGLIB ``lsfitscalexy`` does
(min(x) -> -1, max(x) -> +1, weights divided by max |w|). It also owns the basis size M:
its valid range and its default for a point count.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.errors import InvalidInputError

MIN_BASIS = 4
MAX_BASIS = 5000
MAX_DEFAULT_BASIS = 50

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Design:
    """What a fit needs besides the ordinates: scaled, weighted design and penalty."""

    xa: float
    xb: float
    m: int
    Fw: FloatArray  # (N, m) weighted design matrix
    wn: FloatArray  # (N,) weights scaled to max 1
    K: FloatArray  # (m, m) c -> second derivatives at the nodes
    A: FloatArray  # (m, m) penalty matrix
    fdmax: float
    admax: float


def build_design(x: FloatArray, m: int, w: FloatArray | None) -> Design:
    """Design of M basis functions for abscissas x (N,) and weights w (N,) or None."""
    xa, xb = float(x.min()), float(x.max())
    # ALGLIB lsfitscalexy: [xa, xb] -> [-1, 1], weights divided by max |w|.
    ts = 2.0 * (x - 0.5 * (xa + xb)) / (xb - xa)
    wn = np.ones(x.shape[0]) if w is None else np.abs(w) / np.max(np.abs(w))
    K, A, admax = _basis_operators(m)
    Fw = _design_matrix(ts, K, m, 2.0 / (m - 1)) * wn[:, None]
    fdmax = float(np.max(np.einsum("ij,ij->j", Fw, Fw)))
    return Design(xa, xb, m, Fw, wn, K, A, fdmax, admax)


def default_basis_size(n_points: int) -> int:
    """Default M for N points: one node per ~3 points, within [4, 50]."""
    return int(min(max(MIN_BASIS, round(n_points / 3)), MAX_DEFAULT_BASIS))


def check_basis_size(m: object) -> int:
    if isinstance(m, bool | np.bool_):
        raise InvalidInputError(f"m = {m!r} must be an integer in [{MIN_BASIS}, {MAX_BASIS}]")
    try:
        mm = operator.index(m)  # type: ignore[arg-type]
    except TypeError as exc:
        raise InvalidInputError(
            f"m = {m!r} must be an integer in [{MIN_BASIS}, {MAX_BASIS}]"
        ) from exc
    if not MIN_BASIS <= mm <= MAX_BASIS:
        raise InvalidInputError(f"m = {mm} is out of range; valid: [{MIN_BASIS}, {MAX_BASIS}]")
    return int(mm)


@lru_cache(maxsize=64)
def _basis_operators(m: int) -> tuple[FloatArray, FloatArray, float]:
    """Operators of the natural-cubic cardinal basis on the M-node grid over [-1, 1].

    Returns:
        K (m, m): second derivatives at the nodes, ``M'' = K @ c``;
        A (m, m): penalty ``A_ij = ∫ B_i'' B_j''``; admax = max |A_ii|.
    """
    h = 2.0 / (m - 1)
    # Interior rows of the natural-spline moment equations (uniform grid).
    n_in = m - 2
    T = np.zeros((n_in, n_in))
    idx = np.arange(n_in)
    T[idx, idx] = 2.0 * h / 3.0
    T[idx[1:], idx[:-1]] = h / 6.0
    T[idx[:-1], idx[1:]] = h / 6.0
    R = np.zeros((n_in, m))
    R[idx, idx] = 1.0 / h
    R[idx, idx + 1] = -2.0 / h
    R[idx, idx + 2] = 1.0 / h
    K = np.zeros((m, m))
    K[1:-1] = np.linalg.solve(T, R)
    # B_i'' is piecewise linear: ∫ over a piece of f·g = h/3 (fa ga + fb gb) + h/6 (fa gb + fb ga).
    Q = np.zeros((m, m))
    d = np.full(m, 2.0 * h / 3.0)
    d[[0, -1]] = h / 3.0
    Q[np.arange(m), np.arange(m)] = d
    Q[np.arange(m - 1), np.arange(1, m)] = h / 6.0
    Q[np.arange(1, m), np.arange(m - 1)] = h / 6.0
    A = K.T @ Q @ K
    A = 0.5 * (A + A.T)
    for arr in (K, A):
        arr.setflags(write=False)
    return K, A, float(np.max(np.abs(np.diag(A))))


def _design_matrix(ts: FloatArray, K: FloatArray, m: int, h: float) -> FloatArray:
    """F[i, b] = B_b(t_i) for the natural cardinal basis (ts in [-1, 1])."""
    n = ts.shape[0]
    k = np.clip(np.floor((ts + 1.0) / h).astype(np.intp), 0, m - 2)
    B = (ts - (2.0 * k / (m - 1) - 1.0)) / h
    A = 1.0 - B
    hh = h * h / 6.0
    F = (((A**3 - A) * hh)[:, None]) * K[k] + (((B**3 - B) * hh)[:, None]) * K[k + 1]
    rows = np.arange(n)
    F[rows, k] += A
    F[rows, k + 1] += B
    return F
