"""The compiled fixture-force law against the same law written in numpy (its former form)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.vf_engine.render import (
    SpringLimits,
    command_damping,
    damping_gain,
    render_fixture_force,
    spring_energy,
)


def _reference(x, xdot, x_d, P, k, mass, lim: SpringLimits, d_min=0.0):
    k = min(max(k, 0.0), lim.max_stiffness_n_per_m)
    e = P @ (x_d - x)
    rho = float(np.linalg.norm(e))
    f_spring = k * e
    if k * rho > lim.max_spring_force_n:
        f_spring = f_spring * (lim.max_spring_force_n / (k * rho))
    v_c = P @ xdot
    f_damp = max(damping_gain(k, mass), d_min) * v_c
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
        d_min = rng.choice([0.0, rng.uniform(0.0, 60.0)])  # the charging damper, or none
        got = render_fixture_force(x, xdot, x_d, P, k, 1.5, lim, d_min)
        f, V, p = _reference(x, xdot, x_d, P, k, 1.5, lim, d_min)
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


def test_a_commands_damping_is_critical_or_the_charging_floor_whichever_is_more():
    crit = damping_gain(600.0, 1.5)  # 60 N s/m
    assert command_damping(600.0, 1.5, 5.0) == crit  # above the floor: critical
    assert command_damping(0.0, 1.5, 5.0) == 5.0
    assert command_damping(0.0, 1.5) == 0.0  # no floor: none at k = 0
    assert command_damping(1.0, 1.5) == damping_gain(1.0, 1.5)


@pytest.mark.parametrize("d_min", [math.nan, math.inf, -3.0])
def test_a_damping_floor_that_is_no_damping_renders_as_none(d_min):
    x, xdot, x_d = np.zeros(3), np.array([0.01, 0.0, 0.0]), np.array([0.002, 0.0, 0.0])
    got = render_fixture_force(x, xdot, x_d, np.eye(3), 0.0, 1.5, SpringLimits(), d_min)
    assert np.all(got.force_n == 0.0) and got.damping_power_w == 0.0


def test_a_damper_alone_at_zero_stiffness_only_dissipates():
    # k = 0, floor 5 N s/m, 2 cm/s on a constrained axis: f = −5 · 0.02 = −0.1 N, power
    # 2 mW; the free axis (z) gets nothing. Tolerance 1e-15 (exact arithmetic).
    P = np.diag([1.0, 1.0, 0.0])
    xdot = np.array([0.02, 0.0, 0.05])
    got = render_fixture_force(
        np.zeros(3), xdot, np.full(3, 1e-3), P, 0.0, 1.5, SpringLimits(), 5.0
    )
    assert np.allclose(got.force_n, [-0.1, 0.0, 0.0], atol=1e-15)
    assert got.spring_energy_j == 0.0
    assert got.damping_power_w == pytest.approx(0.1 * 0.02, abs=1e-15)
