"""Piecewise cubics in the local power basis: the fitted spline type and its evaluation.

A fit is held as a piecewise cubic in the local power basis on each piece, so value and
derivatives are one vectorised Horner evaluation; outside the break range it continues
linearly (ALGLIB adds linear end pieces).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import InvalidInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PenalizedSpline1D:
    """A piecewise cubic y(x), linear outside ``[breaks[0], breaks[-1]]``.

    On piece k, ``y = c0 + c1·u + c2·u² + c3·u³`` with ``u = x - breaks[k]`` and
    ``(c0, c1, c2, c3) = coefs[k]``.
    """

    breaks: FloatArray  # (P + 1,) strictly increasing
    coefs: FloatArray  # (P, 4) local power basis, lowest degree first
    rho: float | None = None  # ALGLIB rho used (the GCV choice for the automatic fit)

    @property
    def x_min(self) -> float:
        return float(self.breaks[0])

    @property
    def x_max(self) -> float:
        return float(self.breaks[-1])

    @property
    def n_pieces(self) -> int:
        return int(self.coefs.shape[0])

    def __call__(self, x: ArrayLike) -> FloatArray | float:
        return self.value(x)

    def value(self, x: ArrayLike) -> FloatArray | float:
        """y(x); a float for scalar x, else an array of x's shape."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 0), x)

    def d1(self, x: ArrayLike) -> FloatArray | float:
        """dy/dx."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 1), x)

    def d2(self, x: ArrayLike) -> FloatArray | float:
        """d²y/dx² (zero outside the data range)."""
        return _scalar_or_array(eval_piecewise_cubic(self.breaks, self.coefs, x, 2), x)


def make_spline(breaks: FloatArray, coefs: FloatArray, rho: float) -> PenalizedSpline1D:
    """A :class:`PenalizedSpline1D` holding read-only contiguous copies of the arrays."""
    b = np.ascontiguousarray(breaks, dtype=np.float64)
    c = np.ascontiguousarray(coefs, dtype=np.float64)
    b.setflags(write=False)
    c.setflags(write=False)
    return PenalizedSpline1D(breaks=b, coefs=c, rho=rho)


def eval_piecewise_cubic(
    breaks: FloatArray, coefs: FloatArray, x: ArrayLike, order: int, *, extrapolate: bool = True
) -> FloatArray:
    """Evaluate the ``order``-th derivative (0, 1, 2) of a piecewise cubic.

    Args:
        breaks: (P + 1,) break points.
        coefs: (P, 4) or (P, 4, K) local power coefficients.
        x: Query points, any shape.
        order: 0 (value), 1 or 2.
        extrapolate: True: continue linearly from the end points (value and slope of
            the end piece); False: clamp x to the break range.

    Returns:
        Array of shape ``x.shape`` (+ ``(K,)`` for vector-valued coefficients).
    """
    xq = np.asarray(x, dtype=np.float64)
    lo, hi = breaks[0], breaks[-1]
    xc = np.clip(xq, lo, hi)
    k = np.clip(np.searchsorted(breaks, xc, side="right") - 1, 0, coefs.shape[0] - 1)
    u = xc - breaks[k]
    dx = xq - xc
    if coefs.ndim == 3:  # vector-valued: broadcast over the trailing K axis
        u = u[..., None]
        dx = dx[..., None]
    c0, c1, c2, c3 = np.moveaxis(coefs[k], xq.ndim, 0)  # each x.shape (+ (K,))
    d1 = c1 + u * (2.0 * c2 + u * (3.0 * c3))
    if order == 0:
        v = c0 + u * (c1 + u * (c2 + u * c3))
        return v + d1 * dx if extrapolate else v
    if order == 1:
        return d1
    if order == 2:
        d2 = 2.0 * c2 + u * (6.0 * c3)
        if extrapolate:
            d2 = np.where(dx != 0.0, 0.0, d2)
        return d2
    raise InvalidInputError(f"order = {order!r} is not supported; valid: 0, 1, 2")


def _scalar_or_array(v: FloatArray, x: ArrayLike) -> FloatArray | float:
    return float(v) if np.ndim(x) == 0 else v
