"""The compiled fixture-force law against the same law written in numpy (its former form)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.vf_engine.render import (
    SpringLimits,
    damping_gain,
    render_fixture_force,
    spring_energy,
)


def _reference(x, xdot, x_d, P, k, mass, lim: SpringLimits):
    k = min(max(k, 0.0), lim.max_stiffness_n_per_m)
    e = P @ (x_d - x)
    rho = float(np.linalg.norm(e))
    f_spring = k * e
    if k * rho > lim.max_spring_force_n:
        f_spring = f_spring * (lim.max_spring_force_n / (k * rho))
    v_c = P @ xdot
    f_damp = damping_gain(k, mass) * v_c
    if np.linalg.norm(f_damp) > lim.max_damping_force_n:
        f_damp = f_damp * (lim.max_damping_force_n / np.linalg.norm(f_damp))
    return f_spring - f_damp, spring_energy(k, rho, lim.max_spring_force_n), f_damp @ v_c


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_law_equals_the_numpy_law(seed):
    # Projectors of rank 1–3, errors up to 5 cm and speeds up to 1 m/s (both saturations
    # taken and not), stiffness up to beyond its limit. Tolerance: 1e-12 relative (the
    # same arithmetic in another order: round-off).
    rng = np.random.default_rng(seed)
    lim = SpringLimits()
    saturated = 0
    for _ in range(300):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        axes = Q[:, : rng.integers(1, 4)]
        P = axes @ axes.T
        x, x_d = rng.normal(scale=0.02, size=3), rng.normal(scale=0.02, size=3)
        xdot = rng.normal(scale=0.3, size=3)
        k = rng.uniform(-10.0, 1000.0)
        got = render_fixture_force(x, xdot, x_d, P, k, 1.5, lim)
        f, V, p = _reference(x, xdot, x_d, P, k, 1.5, lim)
        assert np.allclose(got.force_n, f, rtol=1e-12, atol=1e-15)
        assert math.isclose(got.spring_energy_j, V, rel_tol=1e-12, abs_tol=1e-18)
        assert math.isclose(got.damping_power_w, p, rel_tol=1e-12, abs_tol=1e-18)
        assert got.damping_power_w >= 0.0
        saturated += np.linalg.norm(got.force_n) > 0.99 * lim.max_spring_force_n
    assert saturated > 10  # the saturation branches were exercised


@pytest.mark.parametrize("bad", ["x", "x_d", "projector"])
def test_wrong_shapes_are_refused_before_the_kernel_indexes_them(bad):
    args = {"x": np.zeros(3), "x_d": np.full(3, 1e-3), "projector": np.eye(3)}
    args[bad] = np.zeros(2) if bad != "projector" else np.eye(2)
    with pytest.raises(ValueError, match="expected"):
        render_fixture_force(
            args["x"], np.zeros(3), args["x_d"], args["projector"], 500.0, 1.5, SpringLimits()
        )
