"""Experiment metrics on hand-made logs: the passivity margin with a tank that overdraws,
the work bound that needs no tank, and the length of stiffness holds."""

from __future__ import annotations

import numpy as np
import pytest

from pvf.experiments.log import RunLog, Series
from pvf.experiments.metrics import energy_books, hold_spans

VF_DT_S = 0.005


def _log(tank_j, work_j, spring_j=None, held=None) -> RunLog:
    n = len(tank_j)
    t = np.arange(n) * VF_DT_S
    spring = np.zeros(n) if spring_j is None else np.asarray(spring_j, float)
    held = np.zeros(n) if held is None else np.asarray(held, float)
    master = Series(t, {"spring_energy_j": spring, "work_j": np.asarray(work_j, float)})
    vf = Series(t, {"tank_energy_j": np.asarray(tank_j, float), "stiffness_held": held})
    empty = Series(np.zeros(0), {})
    return RunLog(master, vf, empty, empty, empty)


def test_a_tank_that_overdraws_shows_the_energy_it_created():
    # The tank pays 3 mJ of work from 2 mJ and ends at −1 mJ. Counting T itself as storage
    # balances the books (margin 0, the review's finding); a debt stores nothing, so the
    # margin is −1 mJ, and the work delivered (3 mJ) exceeds S_0 (2 mJ). Exact sums, 1e-15 J.
    log = _log(tank_j=[0.002, 0.001, -0.001], work_j=[0.0, 0.001, 0.003])
    books = energy_books(log)
    assert books.margin_j.min() == pytest.approx(-0.001, abs=1e-15)
    delivered, s0 = books.delivered_max_j, books.storage_initial_j
    assert delivered == pytest.approx(0.003, abs=1e-15) and s0 == pytest.approx(0.002)
    assert delivered > s0


def test_a_passive_run_has_a_non_negative_margin_and_delivers_at_most_s0():
    # Work paid from the tank and the spring, T ≥ 0 throughout. Tolerance 1e-15 J.
    log = _log(
        tank_j=[0.010, 0.008, 0.006, 0.009],
        work_j=[0.0, 0.002, 0.003, 0.001],
        spring_j=[0.0, 0.0, 0.001, 0.0],
    )
    books = energy_books(log)
    assert books.margin_j.min() >= -1e-15
    delivered, s0 = books.delivered_max_j, books.storage_initial_j
    assert delivered == pytest.approx(0.003, abs=1e-15) and delivered <= s0


def test_a_hold_lasts_as_many_vf_periods_as_it_has_flagged_ticks():
    # Review finding: a 5-tick hold (25 ms) measured first-to-last tick (20 ms, in float
    # 0.01999…) and was dropped by the 20 ms minimum. Tolerance 1e-12 s.
    held = np.zeros(100)
    held[10:15] = 1.0  # 5 ticks: 25 ms
    held[50:54] = 1.0  # 4 ticks: 20 ms, the minimum, kept
    held[80:81] = 1.0  # 1 tick: 5 ms, dropped
    log = _log(tank_j=np.full(100, 0.002), work_j=np.zeros(100), held=held)
    spans = hold_spans(log)
    assert [d for _, d in spans] == pytest.approx([0.025, 0.020], abs=1e-12)
    starts = [a for a, _ in spans]  # when they began: the flagged first ticks
    assert starts == pytest.approx([log.vf.t_s[10], log.vf.t_s[50]], abs=1e-12)


def test_the_distance_to_a_polyline_is_exact_between_its_vertices():
    # Review finding: measuring to every 4th vertex overstated the path error. Points
    # off a circle of radius 10 mm sampled by 2001 vertices (as the planned paths are):
    # the distance to the polyline is the distance to the circle to within the sagitta
    # of a segment, r (1 − cos(Δθ/2)) = 3.08e-9 m here (+ 1e-12 m of round-off). Seed 4.
    from pvf.experiments.metrics import distance_to_polyline

    th = np.linspace(0.0, np.pi, 2001)
    r = 0.01
    poly = r * np.column_stack([np.cos(th), np.sin(th)])
    rng = np.random.default_rng(4)
    phi = rng.uniform(0.1, np.pi - 0.1, 500)
    off = rng.uniform(-1e-3, 1e-3, 500)
    pts = (r + off)[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
    d = distance_to_polyline(pts, poly)
    sagitta = r * (1.0 - np.cos(0.5 * (th[1] - th[0])))
    assert np.abs(d - np.abs(off)).max() <= sagitta + 1e-12


def test_the_drawing_wander_is_declared_and_can_be_set() -> None:
    # Review finding: the geometry task's cut rests on the surgeon drawing each fixture
    # with a quarter of its wander; that is now an experiment parameter, recorded in the
    # summary (drawing_wander_gains), so a run with equal wander is one option away.
    from pvf.experiments.spec import EXPERIMENTS, drawing_wander_gains

    spec = EXPERIMENTS["geometry-adaptation"]
    assert drawing_wander_gains(spec.load()) == [0.25, 0.25]  # the scenario file's
    equal = spec.with_drawing_wander(1.0).load()
    assert drawing_wander_gains(equal) == [1.0, 1.0]
    # Only the drawings change: every other waypoint is the file's.
    base = spec.load().surgeon.plan
    changed = [i for i, (a, b) in enumerate(zip(base, equal.surgeon.plan, strict=True)) if a != b]
    assert len(changed) == 2 and all(base[i].coag is not None for i in changed)
