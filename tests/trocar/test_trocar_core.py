"""Trocar force processing: tare, low-pass, hysteresis and debouncing, rejection."""

import numpy as np
import pytest
from pydantic import ValidationError

from services.trocar_sensor.core import TrocarConfig, TrocarCore

DT = 0.001


def feed(core, t0, forces):
    return [core.update(t0 + i * DT, f) for i, f in enumerate(forces)]


def test_tare_removes_the_bias_within_noise():
    # Seed 0; noise σ = 0.05 N per axis; mean of 200 samples → bias error σ/√200 ≈ 3.5 mN.
    rng = np.random.default_rng(0)
    bias = np.array([0.3, -0.2, 1.1])
    core = TrocarCore()
    core.tare()
    outs = feed(core, 0.0, bias + rng.normal(scale=0.05, size=(200, 3)))
    assert all(o.taring for o in outs)
    assert np.linalg.norm(core.bias_n - bias) < 0.02
    out = feed(core, 0.2, bias + rng.normal(scale=0.05, size=(500, 3)))[-1]
    assert out.norm_n < 0.05 and not out.contact


def test_contact_has_hysteresis_and_debounce():
    core = TrocarCore(TrocarConfig(cutoff_hz=200.0, debounce_s=0.01))
    outs = feed(core, 0.0, [[0, 0, 0.6]] * 5)  # 5 ms above δ: shorter than the debounce
    assert not outs[-1].contact
    outs = feed(core, 0.005, [[0, 0, 0.6]] * 30)
    assert outs[-1].contact
    outs = feed(core, 0.035, [[0, 0, 0.4]] * 50)  # between off (0.35) and on (0.5): stays
    assert outs[-1].contact
    outs = feed(core, 0.085, [[0, 0, 0.1]] * 50)
    assert not outs[-1].contact


def test_low_pass_attenuates_tremor():
    # A 100 Hz, 1 N sine through a 30 Hz first-order filter: gain 1/√(1+(100/30)²) ≈ 0.29.
    core = TrocarCore(TrocarConfig(contact_on_n=5.0, contact_off_n=4.0))
    t = np.arange(2000) * DT
    outs = feed(core, 0.0, np.column_stack([np.sin(2 * np.pi * 100 * t), 0 * t, 0 * t]))
    amp = max(abs(o.force_n[0]) for o in outs[1000:])
    assert 0.2 < amp < 0.35


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, 1e6], [1, 2]])
def test_bad_samples_are_rejected_and_counted(bad):
    core = TrocarCore()
    assert core.update(0.0, bad) is None
    assert core.rejected == 1
    assert core.update(0.001, [0, 0, 0]) is not None


def test_time_must_increase():
    core = TrocarCore()
    core.update(1.0, [0, 0, 0])
    assert core.update(1.0, [0, 0, 0]) is None and core.rejected == 1


def test_config_errors_name_the_field():
    with pytest.raises(ValidationError, match="contact_off_n"):
        TrocarConfig(contact_on_n=0.5, contact_off_n=0.6)
    with pytest.raises(ValidationError, match="cutoff_hz"):
        TrocarConfig(cutoff_hz=-1.0)


def test_a_tare_is_refused_while_in_contact_and_taken_once_the_tool_is_lifted():
    # Noise-free: 2 N pressing. A tare then would learn 2 N as bias (contact lost while
    # pressing, a false −2 N contact after lift-off); it is refused and nothing changes.
    core = TrocarCore(TrocarConfig(cutoff_hz=200.0, debounce_s=0.01))
    assert feed(core, 0.0, [[0, 0, 2.0]] * 100)[-1].contact
    assert core.tare() is False
    out = feed(core, 0.1, [[0, 0, 2.0]] * 50)[-1]
    assert out.contact and not out.taring
    assert np.array_equal(core.bias_n, np.zeros(3))
    out = feed(core, 0.15, [[0, 0, 0.0]] * 100)[-1]  # lifted: no contact, a tare is taken
    assert not out.contact
    assert core.tare() is True
    assert feed(core, 0.25, [[0, 0, 0.0]])[-1].taring
