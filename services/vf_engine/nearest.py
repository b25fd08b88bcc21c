"""Nearest point on a piecewise-cubic 3-D curve Γ(s), s ∈ [0, 1] (SPEC §3.2).

Minimises g(s) = ½‖x − Γ(s)‖². A warm-started answer (Newton from ``s0``) is only
returned when it is *certified* global. The certificate is kept in the returned
:class:`NearestPoint`; passed back as ``s0`` with the next (nearby) query, it is re-used
while the query moved less than its slack, which makes the tracking path a few scalar
Newton steps. Otherwise the global search runs.

This module holds the public types and the warm-start path; the parts live in one module
each:

* :mod:`services.vf_engine.newton_projection`: Newton on g'(s) = 0 (local minimum);
* :mod:`services.vf_engine.optimality_certificate`: why a local minimum is the global
  one, and for how far the query may move before that must be re-checked;
* :mod:`services.vf_engine.global_root_search`: the search from scratch (all roots of g'
  on the pieces that can hold the answer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import InvalidInputError
from services.vf_engine.global_root_search import GlobalRootSearch
from services.vf_engine.newton_projection import NewtonProjection
from services.vf_engine.optimality_certificate import (
    CERT_MARGIN_M,
    TOL_DISTANCE_M,
    Certificate,
    SubintervalBounds,
)
from services.vf_engine.validate import as_finite_array

__all__ = [
    "CERT_MARGIN_M",
    "TOL_DISTANCE_M",
    "Certificate",
    "FloatArray",
    "NearestPoint",
    "NearestSolver",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class NearestPoint:
    """The point of the curve nearest to a query point.

    Attributes:
        s: Curve parameter of the nearest point, in [0, 1].
        point: (3,) Γ(s) in [m].
        distance_m: ‖x − Γ(s)‖ in [m].
        certificate: Global-optimality certificate (pass this object back as ``s0``).
    """

    s: float
    point: FloatArray  # (3,)
    distance_m: float
    certificate: Certificate | None = field(default=None, repr=False, compare=False)


class NearestSolver:
    """Nearest-point queries on one piecewise cubic (immutable after construction).

    Args:
        breaks: (P + 1,) increasing break points, breaks[0] = 0, breaks[-1] = 1.
        coefs: (P, 4, 3) local power coefficients: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.
    """

    def __init__(self, breaks: FloatArray, coefs: FloatArray) -> None:
        b = np.asarray(breaks, dtype=np.float64)
        c = np.asarray(coefs, dtype=np.float64)
        self._newton = NewtonProjection(b, c)
        self._bounds = SubintervalBounds(b, c)
        self._search = GlobalRootSearch(b, c, self._newton, self._bounds)

    def nearest(self, x: ArrayLike, s0: float | NearestPoint | None = None) -> NearestPoint:
        """Nearest point to ``x``; warm-started from ``s0`` if given.

        Args:
            x: (3,) query point in [m].
            s0: None (global search), a start parameter (clamped to [0, 1]), or the
                previous :class:`NearestPoint` of this curve (re-uses its certificate).

        Returns:
            The global minimum of ‖x − Γ(s)‖ over s ∈ [0, 1] (to 1e-10 m).

        Raises:
            InvalidInputError: x is not 3 finite numbers or s0 is not finite.
        """
        x0, x1, x2 = _coerce_point(x)
        return self._nearest(x0, x1, x2, s0)

    def nearest_xyz(
        self, x: tuple[float, float, float], s0: float | NearestPoint | None = None
    ) -> NearestPoint:
        """:meth:`nearest` for a query given as three floats (no array to unpack)."""
        x0, x1, x2 = x
        if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
            raise InvalidInputError(f"x: all entries must be finite, got {x!r}")
        return self._nearest(x0, x1, x2, s0)

    def _nearest(
        self, x0: float, x1: float, x2: float, s0: float | NearestPoint | None
    ) -> NearestPoint:
        if s0 is None:
            return self._global(x0, x1, x2)
        cert: Certificate | None = None
        if isinstance(s0, NearestPoint):
            s_start = s0.s
            cert = s0.certificate
            if cert is not None and cert.owner is not self:
                cert = None
        else:
            try:
                s_start = float(s0)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(
                    f"s0 = {s0!r} must be None, a number in [0, 1] or a NearestPoint"
                ) from exc
            if not math.isfinite(s_start):
                raise InvalidInputError(f"s0 = {s0!r} must be finite (it is clamped to [0, 1])")
        s_start = 0.0 if s_start < 0.0 else (1.0 if s_start > 1.0 else s_start)
        res = self._newton.solve(x0, x1, x2, s_start)
        if res is None:
            return self._global(x0, x1, x2)
        s, px, py, pz, d = res
        if cert is not None:
            # The certificate's distance margins shrink by at most the query's motion.
            cx, cy, cz = cert.x
            moved = math.sqrt((x0 - cx) ** 2 + (x1 - cy) ** 2 + (x2 - cz) ** 2)
            if (
                moved < cert.slack_m
                and d - TOL_DISTANCE_M <= cert.clearance_m - moved
                and cert.s_lo <= s <= cert.s_hi
            ):
                return NearestPoint(s, np.array((px, py, pz)), d, cert)
        new_cert = self._certify(x0, x1, x2, s, d)
        if new_cert is None:
            return self._global(x0, x1, x2)
        return NearestPoint(s, np.array((px, py, pz)), d, new_cert)

    def nearest_global(self, x: ArrayLike) -> NearestPoint:
        """Nearest point by the global search only (no warm start)."""
        return self._global(*_coerce_point(x))

    def _certify(self, x0: float, x1: float, x2: float, s: float, d: float) -> Certificate | None:
        """Certificate, owned by this solver, that s (distance d) is global for x, or None."""
        return self._bounds.certify(self, x0, x1, x2, s, d)

    def _global(self, x0: float, x1: float, x2: float) -> NearestPoint:
        # self._certify is looked up per call so that it can be replaced on one instance.
        (s, px, py, pz, d), cert = self._search.search(x0, x1, x2, self._certify)
        return NearestPoint(s, np.array((px, py, pz)), d, cert)


def _coerce_point(x: ArrayLike) -> tuple[float, float, float]:
    if type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64:
        x0, x1, x2 = x.tolist()
    else:
        x0, x1, x2 = as_finite_array(x, "x", (3,)).tolist()
    if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
        raise InvalidInputError(f"x: all entries must be finite, got {x!r}")
    return x0, x1, x2
