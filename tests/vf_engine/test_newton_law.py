"""The compiled Newton projection against the scalar Python form it replaced."""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
import pytest

from services.vf_engine.curve import fit_curve
from services.vf_engine.newton_projection import NewtonProjection

MAX_IT = 40  # the module's iteration cap


def _reference(newton: NewtonProjection, x0: float, x1: float, x2: float, s: float):
    """The former scalar iteration, verbatim, on the projection's own coefficient tuples."""
    br = newton._br
    cf = newton._cf
    last = newton._last
    tol2 = newton._tol2
    for _ in range(MAX_IT):
        k = bisect_right(br, s) - 1
        k = 0 if k < 0 else (last if k > last else k)
        (ax, bx, cx, dx, ex, fx, gx, ay, by, cy, dy, ey, fy, gy, az, bz, cz, dz, ez, fz, gz) = cf[k]
        u = s - br[k]
        rx = ax + u * (bx + u * (cx + u * dx)) - x0
        ry = ay + u * (by + u * (cy + u * dy)) - x1
        rz = az + u * (bz + u * (cz + u * dz)) - x2
        vx = bx + u * (ex + u * fx)
        vy = by + u * (ey + u * fy)
        vz = bz + u * (ez + u * fz)
        vv = vx * vx + vy * vy + vz * vz
        if vv == 0.0:
            return None
        gp = rx * vx + ry * vy + rz * vz
        gpp = vv + rx * (ex + u * gx) + ry * (ey + u * gy) + rz * (ez + u * gz)
        if gpp <= 0.0:
            gpp = vv
        s_new = s - gp / gpp
        s_new = 0.0 if s_new < 0.0 else (1.0 if s_new > 1.0 else s_new)
        ds = s_new - s
        if ds * ds * vv < tol2:
            d = math.sqrt(rx * rx + ry * ry + rz * rz)
            return s, rx + x0, ry + x1, rz + x2, d
        s = s_new
    return None


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_newton_equals_the_scalar_form_exactly(seed):
    # Noisy helices, queries near and far, starts anywhere on [0, 1] and exactly on the
    # breaks, at 0 and at 1: the same IEEE operations in the same order, so the same bits
    # (and the same failures, None).
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0 * np.pi, 120)
    pts = np.stack([0.03 * np.cos(t), 0.03 * np.sin(t), 0.004 * t], axis=1)
    curve = fit_curve(pts + rng.normal(scale=1e-4, size=pts.shape))
    newton = NewtonProjection(curve.breaks, curve.coefs)
    starts = [*rng.uniform(0.0, 1.0, 300).tolist(), *curve.breaks.tolist(), 0.0, 1.0]
    for s0 in starts:
        x = pts[rng.integers(len(pts))] + rng.normal(scale=10.0 ** rng.uniform(-4, -1.5), size=3)
        x0, x1, x2 = x.tolist()
        assert newton.solve(x0, x1, x2, s0) == _reference(newton, x0, x1, x2, s0)


def test_integer_queries_take_the_compiled_float_path():
    # An int coordinate or start must not compile another specialisation in a running loop.
    from services.vf_engine.newton_projection import _newton

    newton = NewtonProjection(
        np.array([0.0, 1.0]), np.array([[[0.0] * 3, [1.0, 0, 0], [0.0] * 3, [0.0] * 3]])
    )
    newton.solve(0.5, 0.0, 0.0, 0.5)
    before = len(_newton.signatures)
    assert newton.solve(0, 0, 0, 1) == newton.solve(0.0, 0.0, 0.0, 1.0)
    assert len(_newton.signatures) == before


def test_a_zero_speed_curve_fails_for_the_global_search():
    # A degenerate (point) curve gives Newton no direction: None, as before (without the
    # zero-speed exit the kernel would divide by zero and raise).
    newton = NewtonProjection(np.array([0.0, 1.0]), np.zeros((1, 4, 3)))
    assert newton.solve(0.1, 0.0, 0.0, 0.5) is None
