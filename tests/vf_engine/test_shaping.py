"""Spatial β (15) and fades (18), (19): values at their boundaries and continuity."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.vf_engine.errors import InvalidInputError
from services.vf_engine.shaping import fade_in, fade_out, spatial_beta

D, L = 0.005, 0.02


def test_spatial_beta_boundaries():
    assert spatial_beta(0.0, D, L) == 1.0
    assert spatial_beta(D, D, L) == 1.0
    assert spatial_beta(L, D, L) == 0.0
    assert spatial_beta(1.0, D, L) == 0.0
    assert spatial_beta(0.5 * (D + L), D, L) == pytest.approx(0.5, abs=1e-15)


def test_spatial_beta_is_continuous_and_monotone():
    # Tolerance: a step of 1e-7 m changes β by at most π/(2(l−d))·1e-7 ≈ 1.1e-5.
    rho = np.linspace(0.0, 0.03, 30001)
    beta = np.array([spatial_beta(r, D, L) for r in rho])
    assert np.all(np.diff(beta) <= 1e-15)
    assert np.max(np.abs(np.diff(beta))) <= math.pi / (2 * (L - D)) * (rho[1] - rho[0]) + 1e-12
    # C¹ at d and l: one-sided difference quotients vanish like π²h/(2(l−d)²) ≈ 2.2e-3
    # at h = 1e-7 m; a kink would give ≈ π/(2(l−d)) ≈ 105 instead.
    h = 1e-7
    bound = np.pi**2 * h / (2 * (L - D) ** 2) * 1.01
    assert abs(spatial_beta(D + h, D, L) - 1.0) / h < bound
    assert abs(spatial_beta(L - h, D, L)) / h < bound


@given(t=st.floats(-10, 10), t0=st.floats(-5, 5), dur=st.floats(0.1, 5))
@settings(max_examples=200, deadline=None, derandomize=True)
def test_fades_are_complementary_and_bounded(t, t0, dur):
    out, inn = fade_out(t, t0, dur), fade_in(t, t0, dur)
    assert 0.0 <= out <= 1.0 and 0.0 <= inn <= 1.0
    assert out + inn == pytest.approx(1.0, abs=1e-12)


def test_fade_boundaries():
    assert fade_out(0.0, 0.0, 2.5) == 1.0
    assert fade_out(2.5, 0.0, 2.5) == pytest.approx(0.0, abs=1e-15)
    assert fade_in(-1.0, 0.0, 2.5) == 0.0
    assert fade_in(2.5, 0.0, 2.5) == pytest.approx(1.0, abs=1e-15)
    assert fade_in(1.25, 0.0, 2.5) == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize(("d", "vanish"), [(0.02, 0.005), (-0.001, 0.01), (0.01, 0.01)])
def test_bad_radii_raise(d, vanish):
    with pytest.raises(InvalidInputError, match="d_m"):
        spatial_beta(0.0, d, vanish)


@pytest.mark.parametrize("dur", [0.0, -1.0, math.nan, math.inf])
def test_bad_duration_raises(dur):
    with pytest.raises(InvalidInputError, match="duration_s"):
        fade_in(0.0, 0.0, dur)


@pytest.mark.parametrize("beta", [0.0, 0.1, 0.345, 0.5, 0.9, 1.0])
def test_a_fade_started_from_a_partial_value_stands_at_it(beta):
    # The start times that make a fade-out (18) or a fade-in (19) pass through ``beta``
    # at t = 7 s, duration 2.5 s. Tolerance 1e-12.
    from services.vf_engine.shaping import fade_in_start_for, fade_out_start_for

    t, T = 7.0, 2.5
    assert fade_out(t, fade_out_start_for(t, beta, T), T) == pytest.approx(beta, abs=1e-12)
    assert fade_in(t, fade_in_start_for(t, beta, T), T) == pytest.approx(beta, abs=1e-12)
