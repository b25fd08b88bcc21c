"""Trocar force processing: tare, low-pass, hysteresis and debouncing, rejection."""

import numpy as np
import pytest
from pydantic import ValidationError

from services.trocar_sensor.config import TrocarConfig
from services.trocar_sensor.core import TrocarCore

DT = 0.001
PRESS_2N = np.array([0.0, 0.0, 2.0])  # [N]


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


def tared(bias, cfg=None):
    """A core whose tare on ``bias`` (3,) [N] is over (noise-free)."""
    core = TrocarCore(cfg or TrocarConfig(cutoff_hz=200.0, debounce_s=0.01))
    core.tare()
    feed(core, 0.0, [bias] * core.config.tare_samples)
    assert not core.taring and core.tares_taken == 1
    return core


def test_a_touch_during_a_tare_aborts_it_and_the_old_bias_stays():
    # Noise-free; a 2 N press 5 ms into the 200 ms window (reviewer's case: it was learnt
    # as bias, hiding the press and leaving a false contact after lift-off).
    bias = np.array([0.3, -0.2, 1.1])
    core = tared(bias)
    learnt = core.bias_n
    assert core.tare() is True
    feed(core, 0.2, [bias] * 5 + [bias + PRESS_2N] * 195)
    assert not core.taring and core.tares_aborted == 1 and core.tares_taken == 1
    assert np.array_equal(core.bias_n, learnt)
    assert feed(core, 0.4, [bias + PRESS_2N] * 50)[-1].contact  # the press is seen
    assert not feed(core, 0.45, [bias] * 50)[-1].contact  # no false contact on lift-off


def test_the_start_up_tare_tries_again_until_its_window_is_steady():
    # No bias yet, so an aborted start-up tare measures a new window: the tool brushed
    # the tissue in the first one (1 N for 50 ms), the second is clean.
    bias = np.array([5.0, -3.0, 12.0])  # a large offset, as the simulator may draw
    core = TrocarCore(TrocarConfig(cutoff_hz=200.0))
    core.tare()
    touch = [bias] * 100 + [bias + np.array([1.0, 0, 0])] * 50 + [bias] * 50
    outs = feed(core, 0.0, touch + [bias] * 200)
    assert core.tares_aborted == 1 and core.tares_taken == 1
    assert all(o.taring and not o.contact for o in outs)
    np.testing.assert_allclose(core.bias_n, bias, rtol=0, atol=1e-12)


def test_a_tare_is_refused_while_contact_is_pending_or_the_force_is_near_it():
    core = tared(np.zeros(3))
    feed(core, 0.2, [[0, 0, 0.6]] * 5)  # above δ for 5 ms: contact pending (debounce 10 ms)
    assert not core.in_contact
    assert core.tare() is False and core.tares_refused == 1
    core = tared(np.zeros(3))
    feed(core, 0.2, [[0, 0, 0.4]] * 50)  # between off (0.35) and δ (0.5): near contact
    assert core.tare() is False and core.tares_refused == 1
    assert np.array_equal(core.bias_n, np.zeros(3))


def test_a_debounce_spans_consecutive_valid_samples_only():
    # Two 0.8 N samples 16 ms apart with 15 rejected (NaN) ones between: no contact, where
    # the stamp-time debounce alone confirmed it.
    core = tared(np.zeros(3))
    t0 = 0.2
    assert core.update(t0, [0, 0, 0.8]) is not None
    for i in range(1, 16):
        assert core.update(t0 + i * DT, [np.nan, 0, 0]) is None
    assert not core.update(t0 + 16 * DT, [0, 0, 0.8]).contact


def test_a_jump_of_the_sample_clock_restarts_the_detector_instead_of_wedging_it():
    core = tared(np.zeros(3))
    assert feed(core, 0.2, [[0, 0, 2.0]] * 50)[-1].contact
    assert core.update(1e6, [0, 0, 2.0]) is not None  # one sample stamped in the future
    # Back on the right clock: accepted (the reviewer saw 0 of 5000 accepted), the
    # detector restarted, so contact is confirmed again by its debounce.
    outs = feed(core, 0.251, [[0, 0, 2.0]] * 50)
    assert all(o is not None for o in outs) and outs[-1].contact
    assert core.clock_restarts == 2  # forward to 1e6, back from it
    assert feed(core, 5.0, [[0, 0, 2.0]] * 50)[-1].contact  # a 4.7 s gap: restart 3
    assert feed(core, 0.0, [[0, 0, 0.0]] * 50)[-1] is not None  # a reset to t = 0
    assert core.clock_restarts == 4 and not core.in_contact
    assert core.tare() is True  # nothing left stuck "in contact"
    # A short step back (a reordered sample) is still rejected, not a restart.
    rejected = core.rejected
    assert core.update(0.0, [0, 0, 0]) is None and core.rejected == rejected + 1


def test_settings_that_break_detection_are_rejected_naming_the_field():
    with pytest.raises(ValidationError, match="contact_off_n"):
        TrocarConfig(contact_off_n=0.0)  # contact would never end
    with pytest.raises(ValidationError, match="tare_samples"):
        TrocarConfig(tare_samples=1)  # a bias from one noisy sample


def test_a_touch_over_half_the_tare_window_is_not_learnt():
    # Review of the first steadiness check (block means within contact_off_n = 0.35 N of
    # the mean): a 0.6 N touch over half the window passed and learnt 0.30 N of bias, and
    # a 0.75 N press then read 0.45 N: missed. Now a window is steady only within
    # tare_tolerance_n (0.1 N): an accepted tare learns at most that of a touch.
    bias = np.array([0.3, -0.2, 1.1])
    core = tared(bias)
    learnt = core.bias_n
    touch = bias + np.array([0.0, 0.0, 0.6])
    assert core.tare() is True
    feed(core, 0.2, [bias] * 100 + [touch] * 100)
    assert core.tares_aborted == 1 and np.array_equal(core.bias_n, learnt)
    # The worst accepted touch: just under 2 × tolerance over half the window.
    assert core.tare() is True
    feed(core, 0.4, [bias] * 100 + [bias + np.array([0.0, 0.0, 0.19])] * 100)
    assert core.tares_taken == 2
    assert np.linalg.norm(core.bias_n - bias) <= core.config.tare_tolerance_n


def test_a_sample_in_another_frame_is_rejected_and_counted_by_the_core():
    core = tared(np.zeros(3))
    n = core.rejected
    assert core.update(1.0, np.array([0.0, 0.0, 2.0]), "ati_sensor") is None
    assert core.rejected == n + 1 and core.wrong_frame == 1
    assert "expected 'PSM1'" in core.last_error
    assert core.update(1.001, np.zeros(3), "PSM1") is not None  # its own frame
    assert core.update(1.002, np.zeros(3)) is not None  # frame not known: not checked
    assert core.wrong_frame == 1
    assert TrocarCore(TrocarConfig(frame_id=None)).update(0.0, np.zeros(3), "ati") is not None


@pytest.mark.parametrize("kind", ["wrong frame", "duplicate stamp"])
def test_rejections_interleaved_with_valid_samples_do_not_hold_contact_on(kind):
    # Review finding: each rejection restarted the debounce, so a rejected sample every
    # < 10 ms (a second publisher in another frame, a bridge delivering each sample twice)
    # kept contact on at 0 N for good, and kept it from ever being detected.
    core = tared(np.zeros(3))

    def tick(t, f):
        out = core.update(t, f)
        if kind == "wrong frame":
            core.update(t + 0.5 * DT, [0.0, 0.0, 0.0], frame_id="camera")
        else:
            core.update(t, f)  # the same stamp again: rejected
        return out

    outs = [tick(0.2 + i * DT, PRESS_2N) for i in range(50)]
    assert outs[-1].contact  # detected through the rejections
    outs = [tick(0.25 + i * DT, np.zeros(3)) for i in range(100)]
    assert not outs[-1].contact  # and released
    assert core.rejected >= 150


def test_a_tare_at_the_first_sample_of_a_touch_is_refused():
    # Review finding: the filtered force lags (0.34 N after one 2 N sample at 30 Hz, below
    # the 0.35 N release threshold), so a tare commanded then learnt the tissue force.
    core = tared(np.zeros(3), TrocarConfig(cutoff_hz=30.0))
    feed(core, 0.2, [np.zeros(3)] * 50)
    core.update(0.25, PRESS_2N)
    assert core.tare() is False and core.tares_refused == 1


@pytest.mark.parametrize("restart", [False, True])
def test_a_commanded_tare_whose_window_is_a_steady_touch_is_aborted(restart):
    # Review finding: a touch begun with the window (or a clock restart that began the
    # window again while the tool pressed) is steady, and was taken as the bias: 2 N,
    # then "contact" at 2 N in free air after lift-off.
    core = tared(np.zeros(3))
    feed(core, 0.2, [np.zeros(3)] * 50)
    assert core.tare() is True
    t0 = 0.25
    if restart:
        feed(core, t0, [np.zeros(3)] * 50)
        t0 = 3.0  # the clock jumps 2.7 s: the window starts again
    feed(core, t0, [PRESS_2N] * 300)
    assert core.tares_aborted == 1 and np.array_equal(core.bias_n, np.zeros(3))
    outs = feed(core, t0 + 0.3, [np.zeros(3)] * 100)  # lift-off
    assert not outs[-1].contact and outs[-1].norm_n < 1e-12


def test_settings_under_which_a_tare_learns_contact_or_none_is_seen_are_rejected():
    with pytest.raises(ValidationError, match=r"tare_tolerance_n \(0.4\) must be below"):
        TrocarConfig(tare_tolerance_n=0.4)
    with pytest.raises(ValidationError, match=r"max_force_n \(0.3\) must be above"):
        TrocarConfig(max_force_n=0.3)


@pytest.mark.parametrize(
    ("debounce_s", "period_s", "max_gap_s"), [(0.001, 0.001, 0.005), (0.01, 0.01, 0.015)]
)
def test_contact_is_confirmed_whatever_the_debounce_and_the_sensor_period(
    debounce_s, period_s, max_gap_s
):
    # Diff review: a gap longer than the debounce restarted the pending state, so with a
    # debounce at or below the sensor's period nothing was ever confirmed. The gap bound
    # is its own setting (max_sample_gap_s, above the sensor's period).
    cfg = TrocarConfig(cutoff_hz=200.0, debounce_s=debounce_s, max_sample_gap_s=max_gap_s)
    core = tared(np.zeros(3), cfg)
    outs = [core.update(0.5 + i * period_s, PRESS_2N) for i in range(10)]
    assert outs[-1].contact


def test_one_sample_stamped_ahead_costs_that_sample_only():
    # A sample stamped 0.3 s ahead (within restart_gap_s: no restart) used to make every
    # later sample "not after the last" until the clock caught up: 300 rejected, contact
    # unseen for 0.3 s. Now the next sample, back on the clock, shows it an outlier.
    core = tared(np.zeros(3))
    t0 = 0.2
    feed(core, t0, [[0, 0, 0.0]] * 10)
    assert core.update(t0 + 0.3, [0, 0, 0.0]) is not None  # the outlier
    outs = feed(core, t0 + 10 * DT, [[0, 0, 2.0]] * 30)  # a press, on the right clock
    assert all(o is not None for o in outs) and core.rejected == 0
    assert core.future_stamps == 1 and core.clock_restarts == 0
    first = next(i for i, o in enumerate(outs) if o.contact)
    assert first * DT <= TrocarConfig().debounce_s + 3 * DT  # confirmed by its debounce
    # A duplicate of the sample after a jump is no sign of an outlier: rejected.
    core.update(t0 + 0.1, [0, 0, 2.0])  # a 61 ms gap forward (a pause)
    rejected = core.rejected
    assert core.update(t0 + 0.1, [0, 0, 2.0]) is None and core.rejected == rejected + 1
    assert core.future_stamps == 1
    # Nor is a sample stamped before the one preceding the jump: rejected as out of order.
    core.update(t0 + 0.2, [0, 0, 2.0])  # jump again, from 0.3 to 0.4
    assert core.update(t0 + 0.05, [0, 0, 2.0]) is None and core.future_stamps == 1


def test_an_outlier_during_a_pending_press_changes_nothing_after_it():
    # The state before the outlier comes back with the next sample: the press is
    # confirmed at the same sample, and every later output equals the run without it
    # (before, the debounce restarted, confirming 9 samples late, and the filter took the
    # outlier at full weight, its dt being the jump).
    stamps, press = [0.2 + i * DT for i in range(30)], [0.0, 0.0, 2.0]
    plain = tared(np.zeros(3))
    want = [plain.update(t, press) for t in stamps]
    core = tared(np.zeros(3))
    got = [core.update(t, press) for t in stamps[:8]]
    assert core.update(0.2 + 0.1, [0, 0, 3.0]) is not None  # stamped 0.1 s ahead
    got += [core.update(t, press) for t in stamps[8:]]
    assert core.future_stamps == 1 and core.rejected == 0
    for a, b in zip(got, want, strict=True):
        assert (a.t_s, a.contact, a.norm_n) == (b.t_s, b.contact, b.norm_n)
        assert np.array_equal(a.force_n, b.force_n)


def test_a_second_clock_ahead_of_ours_costs_its_own_samples_only():
    # Review: two publishers in one frame, B's clock 0.1 s ahead of A's, interleaved.
    # Discounting B at every A sample restarted the debounce at each and took B into the
    # filter at full weight: contact held on at 0 N for good. Now each discount restores
    # the state before B: A's samples alone decide, and every B sample is counted.
    core = tared(np.zeros(3))
    feed(core, 0.2, [[0, 0, 2.0]] * 30)
    assert core.in_contact
    t = 0.23
    for i in range(500):  # lifted: both streams read 0 N
        core.update(t + i * DT, [0, 0, 0.0])
        core.update(t + i * DT + 0.1, [0, 0, 0.0])
    assert not core.in_contact  # released
    assert core.future_stamps == 499 and core.rejected == 0  # the last B: no A after it yet


def test_a_late_sample_after_a_real_pause_is_rejected_not_taken_for_the_clock():
    # A pause of 0.2 s, then a sample reordered from within it: out of order, as before;
    # the sample after the pause was on time, not stamped ahead.
    core = tared(np.zeros(3))
    feed(core, 0.2, [[0, 0, 0.0]] * 10)
    assert core.update(0.309 + 0.1, [0, 0, 0.0]) is not None
    assert core.update(0.35, [0, 0, 0.0]) is None and core.future_stamps == 0


@pytest.mark.parametrize("period_ms", [1, 7, 50])
def test_a_second_publisher_ahead_at_up_to_the_sensor_rate_leaves_contact_to_the_force(
    period_ms,
):
    # Second review: a publisher 0.1 s ahead sending less often than max_sample_gap_s
    # (5 ms) was followed after its first discounted sample (a rule since dropped), and
    # its sparse samples each restarted the debounce: contact stayed on at 0 N while it
    # published. Every one of its samples is now discounted, restoring the state.
    core = tared(np.zeros(3))
    for phase, force, n in (("press", 2.0, 100), ("lift", 0.0, 100)):
        for i in range(n):
            t = 0.2 + (0 if phase == "press" else 0.1) + i * DT
            core.update(t, [0, 0, force])
            if i % period_ms == 0:
                core.update(t + 0.1, [0, 0, force])
        if phase == "press":
            assert core.in_contact
    assert not core.in_contact  # released within the lift's 100 ms


def test_a_tare_asked_after_an_outlier_is_judged_on_the_state_before_it_too():
    # A press pending, then an outlier reading 0 N (its dt: the jump, so the filter took
    # it whole and the debounce restarted): a tare asked now was accepted, and forced
    # contact off through a 2 N press. The state before the outlier refuses it.
    core = tared(np.zeros(3))
    feed(core, 0.2, [[0, 0, 2.0]] * 5)  # pending
    core.update(0.3, [0, 0, 0.0])  # stamped ahead
    assert core.tare() is False and core.tares_refused == 1


def test_an_outlier_in_a_tare_window_leaves_it_with_the_next_sample():
    # An outlier reading 3 N in a steady 0.2 N window aborted a commanded tare; it is
    # taken out of the window when the next sample shows it an outlier.
    core = tared(np.zeros(3))
    assert core.tare()
    n = core.config.tare_samples
    feed(core, 1.0, [[0, 0, 0.2]] * (n // 2))
    core.update(1.3, [0, 0, 3.0])  # stamped ahead
    feed(core, 1.0 + (n // 2) * DT, [[0, 0, 0.2]] * (n - n // 2))
    assert core.future_stamps == 1 and core.tares_taken == 2 and core.tares_aborted == 0
    np.testing.assert_allclose(core.bias_n, [0, 0, 0.2], atol=1e-12)


def test_a_restarted_trocar_reports_no_contact_until_a_commanded_tare():
    # Review finding: restarted by the compose script while the tool pressed 2 N into
    # tissue, the start-up tare learnt that force as the bias, and the service reported
    # contact in free air after lift-off (points recorded off the tissue). Restarted, it
    # does not tare at start; until a commanded tare it reports no contact, and that tare
    # is taken even though the untared force reads as a contact. Sensor bias 0.3 N on z.
    bias = np.array([0.0, 0.0, 0.3])
    core = TrocarCore(TrocarConfig(restarted=True))
    assert core.untared
    outs = feed(core, 0.0, [bias + PRESS_2N] * 400)  # in tissue
    assert not any(o.contact for o in outs) and core.tares_taken == 0
    outs = feed(core, 0.4, [bias] * 100)  # lifted off
    assert not any(o.contact for o in outs)
    assert core.tare()  # the operator tares with the tool free
    feed(core, 0.5, [bias] * core.config.tare_samples)
    assert core.tares_taken == 1 and not core.untared
    assert np.linalg.norm(core.bias_n - bias) < 1e-12
    outs = feed(core, 2.0, [bias + PRESS_2N] * 100)
    assert outs[-1].contact  # contact again, against the right bias
    outs = feed(core, 2.1, [bias] * 100)
    assert not outs[-1].contact


def test_a_restarted_trocars_tare_aborted_by_a_touch_does_not_begin_again_on_it():
    # Review finding: the start-up tare's "no bias yet: collect again" applied to a
    # restarted service's commanded tare, whose next window opened on the press that
    # aborted it, and learnt 2.3 N of tissue as the bias. Seed 0, noise σ = 20 mN.
    rng = np.random.default_rng(0)
    bias = np.array([0.0, 0.0, 0.3])
    core = TrocarCore(TrocarConfig(restarted=True))
    feed(core, 0.0, bias + rng.normal(0.0, 0.02, (300, 3)))
    assert core.tare()
    ramp = np.linspace(0.0, 1.0, 50)[:, None] * PRESS_2N
    press = np.vstack([bias + 0 * ramp[:100], bias + ramp, np.tile(bias + PRESS_2N, (600, 1))])
    feed(core, 0.3, press + rng.normal(0.0, 0.02, press.shape))
    assert core.tares_aborted == 1 and core.tares_taken == 0 and core.untared
    assert not core.taring
    outs = feed(core, 1.1, bias + rng.normal(0.0, 0.02, (300, 3)))  # lifted off
    assert not any(o.contact for o in outs)
