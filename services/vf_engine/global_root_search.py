"""Global nearest point on a piecewise-cubic 3-D curve, for when no warm start certifies.

First Newton from the nearest sub-interval end, kept if certified; failing that (points
near the medial axis or beyond a centre of curvature) the exhaustive search: every
minimum of g(s) = ½‖x − Γ(s)‖² is a root of g' or an end point, and g' on a cubic piece
is a quintic, whose roots on all pieces not excluded by their boxes come from one batched
companion-matrix eigenvalue call; the best candidates (roots and s = 0, 1) are polished
by Newton.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.newton_projection import NewtonProjection, Projection
from services.vf_engine.optimality_certificate import Certificate, SubintervalBounds

FloatArray = NDArray[np.float64]
Certify = Callable[[float, float, float, float, float], Certificate | None]
"""(x0, x1, x2, s, d) -> certificate that s at distance d is global for x, or None."""

_N_POLISH = 8  # at most this many global candidates are polished by Newton
_POLISH_MARGIN_M = 1e-7  # ... those within this of the best polished distance
_ONES3 = np.ones(3)


class GlobalRootSearch:
    """The global search on one piecewise cubic (immutable after construction).

    Args:
        breaks: (P + 1,) increasing break points, breaks[0] = 0, breaks[-1] = 1.
        coefs: (P, 4, 3) local power coefficients: Γ = Σ_j coefs[k, j] (s − breaks[k])^j.
        newton: Newton on the same curve.
        bounds: Sub-interval bounds of the same curve.
    """

    def __init__(
        self,
        breaks: FloatArray,
        coefs: FloatArray,
        newton: NewtonProjection,
        bounds: SubintervalBounds,
    ) -> None:
        self._n_pieces = coefs.shape[0]
        self._newton = newton
        self._bounds = bounds
        self._build_quintics(breaks, coefs)

    def _build_quintics(self, b: FloatArray, c: FloatArray) -> None:
        """Static parts of g'(s)·h on each piece as a quintic in v = (s − b_k)/h_k ∈ [0, 1]."""
        h = np.diff(b)
        A = c * (h[:, None] ** np.arange(4))[:, :, None]  # (P, 4, 3) coefficients in v
        a0, a1, a2, a3 = A[:, 0], A[:, 1], A[:, 2], A[:, 3]

        def dot(p: FloatArray, q: FloatArray) -> FloatArray:
            return np.einsum("ij,ij->i", p, q)

        # (Γ − x)·Γ_v with Γ_v = a1 + 2 a2 v + 3 a3 v²; the x-terms are added per query.
        q = np.stack(
            [
                dot(a0, a1),
                2 * dot(a0, a2) + dot(a1, a1),
                3 * dot(a0, a3) + 3 * dot(a1, a2),
                4 * dot(a1, a3) + 2 * dot(a2, a2),
                5 * dot(a2, a3),
                3 * dot(a3, a3),
            ],
            axis=1,
        )  # (P, 6)
        self._q_static = q
        self._q_x = np.stack([a1, 2 * a2, 3 * a3], axis=1)  # (P, 3, 3): q_j -= E_j · x
        self._qa = A  # for vectorised evaluation in v
        self._h = h
        self._b0 = b[:-1]

    def search(
        self, x0: float, x1: float, x2: float, certify: Certify
    ) -> tuple[Projection, Certificate | None]:
        """Global minimiser of the distance to x and its certificate (None if none found)."""
        bounds = self._bounds
        x = np.array((x0, x1, x2))
        xc = x[:, None]
        dk = bounds.knots_T - xc
        dk *= dk
        d2k = _ONES3 @ dk  # (J+1,) squared distances at the sub-interval ends
        i_best = int(np.argmin(d2k))
        # Cheap first try: Newton from the nearest sub-interval end, kept if certified.
        res = self._newton.solve(x0, x1, x2, bounds.knot_s[i_best])
        if res is not None:
            cert = certify(x0, x1, x2, res[0], res[4])
            if cert is not None:
                return res, cert
        # Exhaustive: every minimum of g is a root of some piece's g' or an end point.
        ub2 = float(d2k[i_best])
        lb2 = bounds.box_dist2(xc)
        # Pieces whose boxes are all farther than some point of the curve cannot win.
        keep = np.zeros(self._n_pieces, dtype=bool)
        keep[bounds.sub_piece[lb2 <= ub2 * (1.0 + 1e-9)]] = True
        pieces = np.flatnonzero(keep)
        q = self._q_static[pieces]
        q[:, :3] -= self._q_x[pieces] @ x
        v = _quintic_roots_real_part(q)  # (K, 5) in [0, 1]
        A = self._qa[pieces]  # (K, 4, 3)
        vv = v[:, :, None]
        dr = A[:, None, 0] - x + vv * (A[:, None, 1] + vv * (A[:, None, 2] + vv * A[:, None, 3]))
        dr *= dr
        d2r = (dr @ _ONES3).ravel()
        s_r = (self._b0[pieces, None] + self._h[pieces, None] * v).ravel()
        cand_s = [*s_r.tolist(), 0.0, 1.0]
        cand_d2 = [*d2r.tolist(), float(d2k[0]), float(d2k[-1])]
        order = sorted(range(len(cand_d2)), key=cand_d2.__getitem__)
        best = self._polish(x0, x1, x2, cand_s[order[0]], cand_d2[order[0]])
        for i in order[1:_N_POLISH]:
            if math.sqrt(cand_d2[i]) > best[4] + _POLISH_MARGIN_M:
                break
            res = self._polish(x0, x1, x2, cand_s[i], cand_d2[i])
            if res[4] < best[4]:
                best = res
        return best, certify(x0, x1, x2, best[0], best[4])

    def _polish(self, x0: float, x1: float, x2: float, s: float, d2: float) -> Projection:
        """Newton from a global candidate; the candidate itself if Newton fails."""
        res = self._newton.solve(x0, x1, x2, s)
        if res is None or res[4] * res[4] > d2:
            px, py, pz = self._newton.point(s)
            return s, px, py, pz, math.sqrt(d2)
        return res


def _quintic_roots_real_part(q: FloatArray) -> FloatArray:
    """Real parts of the roots of Σ q[:, j] v^j (K quintics), clipped to [0, 1].

    Every real root in [0, 1] is among them (complex pairs only add harmless candidates).
    A vanishing leading coefficient (a piece of lower degree) is replaced by a tiny
    positive one, which only adds roots far outside [0, 1].
    """
    k = q.shape[0]
    if k == 0:
        return np.zeros((0, 5))
    scale = np.max(np.abs(q), axis=1)
    scale[scale == 0.0] = 1.0
    qn = q / scale[:, None]
    lead = np.maximum(qn[:, 5], 1e-13)  # q5 = 3|a3|² ≥ 0
    comp = np.zeros((k, 5, 5))
    comp[:, 0, :] = -qn[:, 4::-1] / lead[:, None]
    comp[:, np.arange(1, 5), np.arange(4)] = 1.0
    roots = np.linalg.eigvals(comp)
    return np.clip(roots.real, 0.0, 1.0)
