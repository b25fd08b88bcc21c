"""When a 1 kHz loop publishes its state: the simulated ticks in lockstep, the first
sample of each 5 ms period in real time, whatever the input's rate, phase or jitter."""

from __future__ import annotations

import numpy as np
import pytest

from pvf.node import on_state_tick
from pvf.state_pacer import StatePacer


def _published(stamps_s: np.ndarray, lockstep: bool = False) -> np.ndarray:
    pacer = StatePacer(lockstep)
    return np.array([t for t in stamps_s if pacer.due(float(t))])


@pytest.mark.parametrize(
    ("rate_hz", "phase_s", "jitter_s"),
    [(200.0, 0.002, 0.0), (250.0, 0.0, 0.0), (1000.0, 0.0005, 60e-6), (1500.0, 0.0, 0.0)],
)
def test_real_time_states_go_out_at_the_vf_rate_whatever_the_input(rate_hz, phase_s, jitter_s):
    # Seed 0; 10 s of samples. The rule keyed on exact ticks published none of the 200 Hz
    # sensor's (2 ms phase) and 50 Hz of the 250 Hz one (review of the trocar service).
    rng = np.random.default_rng(0)
    t = 1000.0 + phase_s + np.arange(round(10.0 * rate_hz)) / rate_hz
    t = t + rng.uniform(-jitter_s, jitter_s, t.size)
    out = _published(t)
    rate = (out.size - 1) / (out[-1] - out[0])
    assert abs(rate - min(rate_hz, 200.0)) < 1.0  # [Hz]
    assert np.diff(out).max() < 0.005 + 1.0 / rate_hz + 2 * jitter_s + 1e-9  # [s]


def test_a_clock_going_back_starts_the_pacing_again():
    pacer = StatePacer(False)
    assert pacer.due(10.0) and not pacer.due(10.001)
    assert pacer.due(0.0)  # a reset: due at once, not after ten seconds
    assert not pacer.due(0.001) and pacer.due(0.005)


def test_lockstep_states_are_the_ticks_the_engine_waits_for():
    t = np.arange(1000) * 0.001
    assert np.array_equal(_published(t, lockstep=True), t[[on_state_tick(float(x)) for x in t]])
