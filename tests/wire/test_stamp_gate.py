"""The stamp rule of a loop's driving stream (pvf.stamp_gate), on stamp sequences alone.

Each case feeds the gate what its inbox would (only stamps it :meth:`wants`) and records
what it admits. Stamps in [ms]; lead 10 ms, restart gap 500 ms, as the 1 kHz services.
"""

from __future__ import annotations

import pytest

from pvf.stamp_gate import Admission, StampGate

S, OUT, R, H, J = (
    Admission.SERVE,
    Admission.SERVE_AFTER_OUTLIER,
    Admission.RESTART,
    Admission.HOLD,
    Admission.JUMP,
)


WARM_UP_MS = [-8, -7, -6, -5, -4, -3, -2, -1, 0]  # the gate learns the stream's 1 ms period


def _run(
    stamps_ms: list[float], warm_up_ms: list[float] = WARM_UP_MS
) -> tuple[StampGate, list[Admission | None]]:
    """Admissions per stamp after the warm-up (``None``: the gate did not want it)."""
    gate = StampGate(max_lead_s=0.010, restart_gap_s=0.5)
    for ms in warm_up_ms:
        assert gate.admit(ms * 1e-3) is Admission.SERVE
    out: list[Admission | None] = []
    for ms in stamps_ms:
        t = ms * 1e-3
        out.append(gate.admit(t) if gate.wants(t) else None)
    return gate, out


def test_a_steady_stream_is_served_sample_by_sample_and_repeats_are_not_wanted() -> None:
    gate, out = _run([1, 2, 2, 3, 13])  # 13: exactly the lead ahead of 3
    assert out == [S, S, None, S, S]
    assert (gate.outliers, gate.restarts) == (0, 0)


def test_one_sample_ahead_is_held_then_dropped_when_the_stream_goes_on_without_it() -> None:
    gate, out = _run([1, 2, 400, 3, 4])
    assert out == [S, S, H, OUT, S]
    assert gate.outliers == 1 and gate.outlier_s == pytest.approx(0.4)
    assert gate.last_s == pytest.approx(0.004)


def test_a_held_sample_offered_again_is_not_decided_twice() -> None:
    _, out = _run([1, 400, 400, 2])
    assert out == [S, H, None, OUT]


def test_a_gap_in_the_stream_costs_one_sample_once() -> None:
    gate, out = _run([1, 2, 300, 301, 302])
    assert out == [S, S, H, J, S]
    assert gate.outliers == 0 and gate.last_s == pytest.approx(0.302)


def test_a_clock_set_back_beyond_the_gap_is_a_restart_and_within_it_is_not_wanted() -> None:
    gate, out = _run([1000, 1001, 600, 400, 401, 402], warm_up_ms=[992 + k for k in range(8)])
    # 600: 401 ms behind, within the gap: old. 400: held until 401 confirms the restart.
    assert out == [S, S, None, H, R, S]
    assert gate.restarts == 1


def test_one_old_sample_replayed_is_held_then_dropped_not_taken_as_a_restart() -> None:
    # Review finding (fault campaign): a PSM state 2 s old, replayed once, was served as
    # a restart, and the slave commanded the PSM to its old joints.
    gate, out = _run([2000, 2001, 5, 2002, 2003], warm_up_ms=[1992 + k for k in range(8)])
    assert out == [S, S, H, OUT, S]
    assert (gate.restarts, gate.outliers) == (0, 1) and gate.outlier_s == pytest.approx(0.005)


def test_a_restart_while_holding_forgets_the_held_sample() -> None:
    gate, out = _run([1000, 1300, 1, 2, 3], warm_up_ms=[992 + k for k in range(8)])
    assert out == [S, H, H, R, S]
    assert (gate.outliers, gate.restarts) == (0, 1)


def test_two_outliers_in_a_row_are_taken_as_a_jump_as_documented() -> None:
    _, out = _run([1, 300, 301, 2, 3])
    assert out == [S, H, J, None, None]  # the stream's own samples now look old


@pytest.mark.parametrize("period_ms", [12.5, 40.0, 100.0])
def test_a_stream_slower_than_the_fixed_lead_is_served_sample_by_sample(period_ms: float) -> None:
    # Review finding: with a fixed 10 ms lead, an 80 Hz stream had every other sample
    # held and passed over (500 of 1000 served, none counted). Jitter ±20 % of a period,
    # seed 3.
    import numpy as np

    rng = np.random.default_rng(3)
    stamps = np.cumsum(period_ms * (1.0 + rng.uniform(-0.2, 0.2, 200)))
    _, out = _run(list(stamps), warm_up_ms=[])
    # The second sample waits (no period learnt yet); from the third on, one by one.
    assert out == [S, H, J] + [S] * 197
    # An outlier 4 s ahead is still one (beyond 4 periods): held, then dropped.
    gate = StampGate(max_lead_s=0.010, restart_gap_s=0.5)
    for ms in stamps:
        gate.admit(ms * 1e-3)
    last_ms = stamps[-1]
    assert gate.admit((last_ms + 4000.0) * 1e-3) is H
    assert gate.admit((last_ms + period_ms) * 1e-3) is OUT


def test_one_outlier_does_not_teach_the_gate_a_longer_period() -> None:
    _, out = _run([1, 400, 2, 3, 700, 4, 5])
    assert out == [S, H, OUT, S, H, OUT, S]


def test_a_second_stream_interleaved_ahead_never_takes_the_gate_over() -> None:
    # Review finding: learnt from every sample offered, the period grew with the steps
    # to a second publisher 20 ms (or 8 s) ahead until that one was served and the real
    # stream passed over. Learnt from served samples only, each forged one is an outlier.
    for ahead_ms in (20.0, 8000.0):
        stamps = [x for k in range(1, 41) for x in (float(k), k + ahead_ms)]
        gate, out = _run(stamps)
        assert out == [S, H] + [OUT, H] * 39
        assert gate.outliers == 39 and gate.last_s == pytest.approx(0.040)


@pytest.mark.parametrize(("lead", "gap"), [(0.0, 0.5), (-1.0, 0.5), (0.5, 0.5), (0.6, 0.5)])
def test_bounds_are_checked_naming_both(lead: float, gap: float) -> None:
    with pytest.raises(ValueError, match="valid: 0 < max_lead_s < restart_gap_s"):
        StampGate(lead, gap)
