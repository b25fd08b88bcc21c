"""The master's compiled torque saturation against its former numpy form."""

from __future__ import annotations

import numpy as np
import pytest

from services.master.core import _saturate


def _reference(tau_free, tau_fixture, lo, hi):
    tau = tau_free + tau_fixture
    if ((tau <= hi) & (tau >= lo)).all():
        return tau, 1.0
    free = np.minimum(np.maximum(tau_free, lo), hi)
    up, down = tau_fixture > 0.0, tau_fixture < 0.0
    share = 1.0
    if up.any():
        share = min(share, float(((hi - free)[up] / tau_fixture[up]).min()))
    if down.any():
        share = min(share, float(((lo - free)[down] / tau_fixture[down]).min()))
    share = max(share, 0.0)
    return np.minimum(np.maximum(free + share * tau_fixture, lo), hi), share


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_saturation_equals_the_numpy_one(seed):
    # Torques from well within to 3× beyond the MTM's limits; exact equality expected
    # (the same operations on the same floats), tolerance 1e-15 relative for safety.
    rng = np.random.default_rng(seed)
    hi = np.array([1.86083, 3.21662, 1.95978, 0.30901, 0.09684, 0.09684, 0.02288])
    lo = -hi
    cut = 0
    for _ in range(500):
        tau_free = rng.uniform(-1.5, 1.5, 7) * hi
        tau_fixture = rng.uniform(-1.5, 1.5, 7) * hi * rng.choice([0.0, 1.0], 7)
        tau = np.empty(7)
        share = _saturate(tau_free, tau_fixture, lo, hi, tau)
        want_tau, want_share = _reference(tau_free, tau_fixture, lo, hi)
        assert share == pytest.approx(want_share, rel=1e-15, abs=1e-15)
        assert np.allclose(tau, want_tau, rtol=1e-15, atol=0.0)
        assert np.all((tau >= lo) & (tau <= hi)) and 0.0 <= share <= 1.0
        cut += share < 1.0
    assert cut > 50  # the saturating branch was exercised


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_torque_is_never_clipped_into_a_finite_one(bad):
    # numpy's clip turned ±inf into ±ftmax, which the core's finite check then passed.
    hi = np.ones(3)
    tau_free = np.array([0.5, bad, 0.0])
    tau = np.empty(3)
    _saturate(tau_free, np.zeros(3), -hi, hi, tau)
    assert not np.isfinite(tau).all()
