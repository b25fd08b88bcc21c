"""Seeds: ``--seed`` reaches the run, and a sweep's table says what its runs measured.

The run is the pose experiment compressed to 0.35× and cut at 8 s (its first guided window
starts at 2.1 s), seeds 2 and 3, ours and no fixture. The statistics are checked on
hand-made summaries to 1e-12.
"""

from __future__ import annotations

import json
import statistics

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from pvf.cli.main import app
from pvf.experiments.seeds import (
    SeedListError,
    parse_seeds,
    run_seeds,
    seeds_table,
    sweep_summary,
)
from pvf.experiments.spec import EXPERIMENTS


def test_parse_seeds_takes_lists_and_ranges_in_order_without_duplicates():
    assert parse_seeds("1-3,7") == (1, 2, 3, 7)
    assert parse_seeds(" 5 , 2-3 , 3 ") == (5, 2, 3)
    assert parse_seeds("0") == (0,)


@pytest.mark.parametrize("bad", ["", "x", "-1", "3-1", "1,,2", "1-200", "2.5"])
def test_parse_seeds_rejects_anything_else_naming_the_valid_form(bad):
    with pytest.raises(SeedListError, match="seed list"):
        parse_seeds(bad)


def _summary(seed: int, ours_m: float, off_m: float, margin_j: float) -> dict[str, object]:
    def metrics(rms: float, margin: float) -> dict[str, object]:
        m = {"lateral_error_rms_m": rms, "passivity_margin_min_j": margin, "tank_min_j": 0.002}
        return {"metrics": m}

    return {
        "seed": seed,
        "runs": {"ours": metrics(ours_m, margin_j), "no_fixture": metrics(off_m, 0.0)},
        "path_error_rms_reduction": 1.0 - ours_m / off_m,
        "path_error_rms_reduction_whole": 0.3,
    }


def test_sweep_statistics_and_table_from_known_summaries():
    sweep = sweep_summary(
        "pose-adaptation",
        [
            _summary(1, 0.1e-3, 0.3e-3, -3e-17),
            _summary(2, 0.2e-3, 0.4e-3, -1e-3),
            _summary(3, 0.172e-3, 0.341e-3, 0.0),  # −49.56 %: rounds to −50 %, misses it
        ],
    )
    cuts = (2.0 / 3.0, 0.5, 1.0 - 0.172 / 0.341)
    assert sweep["cut_mean"] == pytest.approx(sum(cuts) / 3, abs=1e-12)
    assert sweep["cut_sd"] == pytest.approx(statistics.stdev(cuts), abs=1e-12)
    assert (sweep["cut_min"], sweep["cut_max"]) == pytest.approx((cuts[2], 2 / 3), abs=1e-12)
    assert sweep["seeds_meeting_target"] == 2
    table = seeds_table(sweep)
    assert "| 1 | 0.100 | 0.300 | -66.7 % | -30.0 % | +0.0000 | +0.0000 | 2.000 |" in table
    assert "| 2 | 0.200 | 0.400 | -50.0 % | -30.0 % | -1.0000 | +0.0000 |" in table
    # one decimal, so that a seed shown at the target is one that meets it
    assert "| 3 | 0.172 | 0.341 | -49.6 % |" in table
    assert "2 of 3 seeds meet the -50.0 % target" in table
    assert "margin min ours [mJ] | margin min no_fixture [mJ] |" in table  # variants' order


def test_a_sweep_runs_each_seed_and_the_seed_changes_the_surgeon(tmp_path):
    spec = EXPERIMENTS["pose-adaptation"].compressed(0.35)
    sweep = run_seeds(spec, (2, 3), tmp_path, duration_s=8.0)
    rows = sweep["seeds"]
    assert [r["seed"] for r in rows] == [2, 3]
    for r in rows:
        summary = json.loads((tmp_path / f"seed-{r['seed']}" / "summary.json").read_text())
        assert summary["seed"] == r["seed"]
        with (tmp_path / f"seed-{r['seed']}" / "run.mcap").open("rb") as f:
            meta = {k: v for m in make_reader(f).iter_metadata() for k, v in m.metadata.items()}
        assert meta["seed"] == str(r["seed"])
        assert r["margin_min_j"]["ours"] >= -1e-12  # SPEC §3.5, round-off tolerance
    # Other hands, other errors: the unguided runs differ by more than round-off.
    off = [r["path_error_rms_no_fixture_m"] for r in rows]
    assert abs(off[0] - off[1]) > 1e-6
    assert (tmp_path / "seeds.md").read_text().startswith("### pose-adaptation: 2 seeds")
    assert json.loads((tmp_path / "seeds.json").read_text())["seeds"][1]["seed"] == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["seeds", "nope"], "valid: pose-adaptation, geometry-adaptation"),
        (["seeds", "pose-adaptation", "--seeds", "4-2"], "runs backwards"),
        (["seeds", "pose-adaptation", "--variants", "mine"], "valid variants are ours"),
    ],
)
def test_the_seeds_command_refuses_bad_input_with_one_line(args, message, tmp_path):
    res = CliRunner().invoke(app, ["experiment", *args, "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error:") and message in res.output
    assert "Traceback" not in res.output
    assert not any(tmp_path.iterdir())  # nothing ran


def test_help_keeps_the_units():
    res = CliRunner().invoke(app, ["experiment", "pose-adaptation", "--help"])
    assert res.exit_code == 0
    assert "[s]; default: the scenario's" in res.output
    assert "--seed" in res.output


def test_the_compare_table_shows_round_off_margins_as_zero_and_real_ones_signed():
    from pvf.experiments.compare import compare_table

    def run(margin_j: float) -> dict[str, object]:
        return {"metrics": {"passivity_margin_min_j": margin_j}, "real_time_factor": 2.0}

    summary = {
        "experiment": "pose-adaptation",
        "duration_s": 60.0,
        "seed": 1,
        "runs": {"ours": run(-3e-17), "no_tank": run(-1.385e-3)},
    }
    table = compare_table([summary])
    assert "| passivity margin min [mJ] | +0.0000 | -1.3850 |" in table
    assert "(60 s simulated, seed 1)" in table  # no drawing gains: none named
    drawn = compare_table([{**summary, "drawing_wander_gains": [1.0, 1.0]}])
    assert "seed 1, drawing wander ×1, 1)" in drawn  # review: a run's header said nothing
