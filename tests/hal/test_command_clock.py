"""Which commands re-arm a robot-side watch (hal.dvrk.command_clock), on synthetic
stamps and arrival times [s]. Exact: the rule compares floats as given."""

from __future__ import annotations

import pytest

from hal.dvrk.command_clock import TOLERANCE_S, CommandClock


def _live(clock: CommandClock, stamps_and_arrivals: list[tuple[float, float]]) -> list[bool]:
    return [clock.offer(s, a) for s, a in stamps_and_arrivals]


def test_a_stream_at_1_khz_is_live_and_a_late_check_is_too() -> None:
    clock = CommandClock()
    assert _live(clock, [(10.0 + 0.001 * k, 0.001 * k) for k in range(5)]) == [True] * 5
    # The watch looked again 40 ms later (a GC pause): 40 ms on both clocks.
    assert clock.offer(10.044, 0.044) and clock.ref_s == 10.044


def test_one_payload_replayed_never_rearms() -> None:
    clock = CommandClock()
    clock.offer(10.0, 0.0)
    assert _live(clock, [(10.0, 0.001 * k) for k in range(1, 50)]) == [False] * 49


def test_two_old_payloads_replayed_in_turn_never_rearm() -> None:
    # Review finding: "newer, or far behind" took each of them in turn.
    clock = CommandClock()
    clock.offer(100.0, 0.0)
    offers = [((10.0, 20.0)[k % 2], 0.001 * k) for k in range(1, 60)]
    assert not any(_live(clock, offers)) and clock.ref_s == 100.0


@pytest.mark.parametrize("lead_s", [0.2, 100.0])
def test_one_command_glitched_ahead_leaves_the_clock_where_it_was(lead_s: float) -> None:
    # Review findings: taken as the reference, it made the live commands after it look
    # old (a hold with commands flowing), and states stamped on the arm's clock replays.
    clock = CommandClock()
    clock.offer(10.0, 0.0)
    assert not clock.offer(10.001 + lead_s, 0.001)
    assert (
        _live(clock, [(10.001 + 0.001 * k, 0.001 + 0.001 * k) for k in range(1, 5)]) == [True] * 4
    )
    assert clock.ref_s == pytest.approx(10.005) and clock.restarts == 0


def test_a_clock_that_went_back_is_live_from_its_second_command() -> None:
    clock = CommandClock()
    clock.offer(100.0, 0.0)
    assert _live(clock, [(3.0, 0.010), (3.001, 0.011), (3.002, 0.012)]) == [False, True, True]
    assert clock.restarts == 1 and clock.ref_s == 3.002


def test_stamps_running_ahead_of_arrival_by_more_than_the_tolerance_are_not_live() -> None:
    clock = CommandClock()
    clock.offer(10.0, 0.0)
    assert not clock.offer(10.0 + 0.001 + TOLERANCE_S + 1e-6, 0.001)
    with pytest.raises(ValueError, match="valid"):
        CommandClock(tolerance_s=0.0)


def test_two_close_old_commands_replayed_in_turn_restart_the_clock_once_a_second() -> None:
    # Review finding: 90.000 s and 90.001 s replayed in turn follow each other, and each
    # pair was confirmed as a restarted clock: a stopped arm's watch stayed armed. A
    # restart back is confirmed at most once per RESTART_EVERY_S of arrival time.
    from hal.dvrk.command_clock import RESTART_EVERY_S

    clock = CommandClock()
    clock.offer(100.0, 0.0)
    offers = [((90.0, 90.001)[k % 2], 0.001 * k) for k in range(1, 400)]  # 0.4 s of them
    assert sum(_live(clock, offers)) == 1 and clock.restarts == 1
    later = 0.4 + RESTART_EVERY_S
    assert _live(clock, [(90.0, later), (90.001, later + 0.001)]) == [False, True]
    # A jump ahead is always confirmed: a live stream takes the clock back at once.
    assert _live(clock, [(100.5, later + 0.002), (100.501, later + 0.003)]) == [False, True]
