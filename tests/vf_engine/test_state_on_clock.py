"""The engine's slave and trocar states off the master's clock (state_on_clock.OnClock).

Fault campaign finding: one slave state stamped 0.3 s ahead (or 1 s behind, or replayed)
zeroed the fixture for a VF tick, and its fade-in took 0.43 s to come back. Now the state
before it stands while still fresh, and the odd one is counted once.
"""

from __future__ import annotations

import pytest

from pvf.inbox import Inbox
from pvf.messages import TrocarState
from services.vf_engine.state_on_clock import OnClock, state_stamp_s

TIMEOUT_S = 0.05


def _state(t_s: float, sample_t_s: float | None = None) -> TrocarState:
    return TrocarState(
        t_s=t_s,
        seq=0,
        sample_t_s=sample_t_s,
        force_n=(0.0, 0.0, 1.0),
        norm_n=1.0,
        contact=True,
        taring=False,
        rejected=0,
    )


def _inbox() -> Inbox[TrocarState]:
    return Inbox("pvf/trocar/state", lambda b: _state(0.0))


@pytest.mark.parametrize("odd_t_s", [1.3, 0.0, 1.0 - 0.3, 101.0])
def test_a_state_off_the_clock_leaves_the_one_before_standing_counted_once(odd_t_s: float):
    clock, inbox = OnClock[TrocarState](TIMEOUT_S), _inbox()
    good = _state(0.995)
    assert clock.pick(inbox, good, 1.000) is good
    odd = _state(odd_t_s)
    for t in (1.005, 1.010, 1.015):  # the odd one stays the inbox's newest for 3 ticks
        assert clock.pick(inbox, odd, t) is good
    assert inbox.rejected == 1 and "off the master's clock" in inbox.last_error
    assert clock.pick(inbox, _state(1.015), 1.020).t_s == 1.015  # the stream goes on


def test_without_a_fresh_state_to_fall_back_on_the_newest_is_used_stale():
    clock, inbox = OnClock[TrocarState](TIMEOUT_S), _inbox()
    good, odd = _state(0.995), _state(1.5)
    clock.pick(inbox, good, 1.0)
    assert clock.pick(inbox, odd, 1.06) is odd  # the one before is 65 ms old: stale too
    assert inbox.rejected == 0


def test_a_trocar_state_is_as_old_as_its_raw_sample():
    assert state_stamp_s(_state(1.0, sample_t_s=0.9)) == 0.9
    clock, inbox = OnClock[TrocarState](TIMEOUT_S), _inbox()
    good = _state(0.995, sample_t_s=0.994)
    clock.pick(inbox, good, 1.0)
    # Published on time, but its values are from a sample 0.5 s old: off the clock.
    assert clock.pick(inbox, _state(1.005, sample_t_s=0.505), 1.005) is good


def test_a_fresh_state_delivered_after_a_newer_one_is_refused_counted_once():
    # Review finding: a "following" slave state sent before a "clutched" one and delivered
    # after it, still within the timeout, stood for it for a VF tick.
    clock, inbox = OnClock[TrocarState](TIMEOUT_S), _inbox()
    newer, late = _state(0.995), _state(0.990)
    assert clock.pick(inbox, newer, 1.000) is newer
    for t in (1.000, 1.005):
        assert clock.pick(inbox, late, t) is newer
    assert inbox.rejected == 1 and "older than the state in use" in inbox.last_error
    assert clock.pick(inbox, newer, 1.010) is newer  # the same one again is no refusal
    assert inbox.rejected == 1
