"""The paper's experiments, compressed in time, on the whole simulated system over Zenoh.

Each experiment runs its scenario at 0.35× its length (the surgeon moves 1/0.35 times
faster, fades last 0.35 × 2.5 s), for our tank and for the no-tank baseline, in two
processes at once. Seeds: the scenarios' (1). The assertions are the paper's qualitative
features and the passivity inequality of SPEC §3.5 with a round-off tolerance of 1e-12 J.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvf.experiments.log import read_run
from pvf.experiments.report import run_experiment
from pvf.experiments.spec import EXPERIMENTS, Variant
from services.vf_engine.config import EngineConfig

FACTOR = 0.35
ROUND_OFF_J = 1e-12
CFG = EngineConfig()
K_MAX, EPS, T_BAR = CFG.k_max_n_per_m, CFG.tank_lower_j, CFG.tank_upper_j


@pytest.fixture(scope="module")
def pose(tmp_path_factory):
    out = tmp_path_factory.mktemp("pose")
    spec = EXPERIMENTS["pose-adaptation"].compressed(FACTOR)
    summary = run_experiment(spec, out, variants=(Variant.OURS, Variant.NO_TANK), jobs=2)
    return spec, out, summary


@pytest.fixture(scope="module")
def geometry(tmp_path_factory):
    out = tmp_path_factory.mktemp("geometry")
    spec = EXPERIMENTS["geometry-adaptation"].compressed(FACTOR)
    summary = run_experiment(spec, out, variants=(Variant.OURS, Variant.NO_TANK), jobs=2)
    return spec, out, summary


def _m(summary, variant):
    return summary["runs"][variant]["metrics"]


def test_pose_outputs_exist_and_parse(pose):
    _, out, summary = pose
    assert (out / "figure.png").stat().st_size > 10_000

    def no_nan(token: str) -> None:  # strict JSON: NaN and Infinity are not JSON
        raise AssertionError(f"summary.json holds {token}")

    text = (out / "summary.json").read_text()
    summary = json.loads(text, parse_constant=no_nan)
    assert summary["experiment"] == "pose-adaptation"
    assert summary["runs"]["no_tank"]["metrics"]["tank_min_j"] is None  # no tank: nothing
    assert summary["runs"]["ours"]["lockstep_timeouts"] == 0


def test_the_pose_line_is_logged_as_it_tracks_its_fit(pose):
    # The predefined line first, then the line as it moves (the same version, every 0.5 s
    # of simulated time), with the points of its fit.
    _, out, _ = pose
    lines = [f for f in read_run(out / "run.mcap").fixtures if f.kind == "line"]
    assert len(lines) > 5
    assert [f.seq for f in lines] == sorted({f.seq for f in lines})  # in order, no repeat
    moved = np.abs(np.array(lines[-1].samples_m) - np.array(lines[0].samples_m)).max()
    assert moved > 1e-3  # [m]: the predefined line is 1.5 mm and 6° off line 1
    assert len(lines[-1].points_m) >= 10


def test_pose_stiffness_reaches_k_max_and_the_user_can_leave(pose):
    _, out, summary = pose
    assert _m(summary, "ours")["k_max_n_per_m"] >= 0.98 * K_MAX
    log = read_run(out / "run.mcap")
    t, k = log.vf.t_s, log.vf["k_n_per_m"]
    free = (t > 21.0 * FACTOR) & (t < 24.0 * FACTOR)  # lifted, between the two regions
    assert k[free].min() < 1.0  # beyond l the stiffness vanishes: the user left the fixture
    x = log.vf["fixture_origin_m"][:, 0]
    assert abs(x[-1] - x[np.searchsorted(t, 20.0 * FACTOR)]) > 0.005  # the line moved to region 2


def test_pose_tank_bounds_and_passivity(pose):
    _, _, summary = pose
    ours = _m(summary, "ours")
    assert ours["tank_min_j"] >= EPS - 1e-9
    assert ours["tank_max_j"] <= T_BAR + 1e-12
    assert ours["tank_underflows"] == 0
    assert ours["passivity_margin_min_j"] >= -ROUND_OFF_J
    # The baseline creates energy (tens of µJ here: the line engages only once converged,
    # so little is at stake; 1e-5 J is still seven orders above round-off).
    assert _m(summary, "no_tank")["passivity_margin_min_j"] < -1e-5
    # The bound that needs no tank: what the fixture delivered never exceeds S_0; the
    # baseline (S_0 = 0) delivers energy it never had.
    assert ours["work_delivered_max_j"] <= ours["storage_initial_j"] + ROUND_OFF_J
    no_tank = _m(summary, "no_tank")
    assert no_tank["work_delivered_max_j"] > no_tank["storage_initial_j"] + 1e-5


def test_geometry_two_fixtures_fitted_faded_in_and_passive(geometry):
    _, out, summary = geometry
    ours = _m(summary, "ours")
    assert ours["fixtures_fitted"] == 2
    # Held while the tank could not pay for the stiffness asked. (Where, in the full run:
    # when the redraw begins, the first fixture's attraction point jumps between two
    # near branches of its curve and the tank pays for the spring's stretch; the second
    # fade-in needs no hold. Review finding: this comment, and the README, had put it at
    # the second fade-in.)
    assert ours["stiffness_holds"] >= 1
    assert len(ours["stiffness_hold_start_s"]) == ours["stiffness_holds"]
    assert ours["passivity_margin_min_j"] >= -ROUND_OFF_J
    assert ours["tank_min_j"] >= EPS - 1e-9 and ours["tank_max_j"] <= T_BAR + 1e-12
    log = read_run(out / "run.mcap")
    t, k = log.vf.t_s, log.vf["k_n_per_m"]
    held = log.vf["stiffness_held"] > 0.5
    for start in ours["stiffness_hold_start_s"]:  # each begins at a tick the engine flagged
        assert held[np.searchsorted(t, start - 1e-9)], start
    second = t > 54.0 * FACTOR
    assert k[second].max() >= 0.98 * K_MAX  # the second fixture faded in to K_max
    redraw = (t > 36.0 * FACTOR) & (t < 50.0 * FACTOR)  # pressed at 32 s, faded by 34.5 s
    assert k[redraw].max() < 1.0  # the first faded out while the pedal was held
    assert _m(summary, "no_tank")["passivity_margin_min_j"] < -1e-5


def test_plot_redraws_the_figure_from_the_log_and_compare_writes_the_table(pose, tmp_path):
    from typer.testing import CliRunner

    from pvf.cli.main import app

    _, out, _ = pose
    target = tmp_path / "again.png"
    res = CliRunner().invoke(app, ["plot", str(out / "run.mcap"), "--out", str(target)])
    assert res.exit_code == 0, res.output
    assert target.stat().st_size > 10_000
    res = CliRunner().invoke(app, ["experiment", "compare", "--out", str(out.parent)])
    assert res.exit_code == 0, res.output
    assert "| passivity margin min [mJ] |" in res.output
    assert "| tank underflows (T < ε) | 0 |" in res.output
    assert "| tank min / max [mJ] |" in res.output and "– / –" in res.output  # no tank
    assert (out.parent / "compare.md").is_file()


def test_plot_rejects_a_log_that_is_not_an_experiment(tmp_path):
    from typer.testing import CliRunner

    from pvf.cli.main import app

    # (b"abcde": too short for a record header, a struct.error: a traceback in review)
    for content in (b"not an mcap", b"abcde"):
        bogus = tmp_path / "x.mcap"
        bogus.write_bytes(content)
        res = CliRunner().invoke(app, ["plot", str(bogus)])
        assert res.exit_code == 2
        assert f"error: {bogus} is not a readable MCAP file" in res.output, res.output


def _children(pid: int) -> set[int]:
    """Direct children of ``pid`` (Linux /proc)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out.update(int(c) for c in text)
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"  # a zombie is gone too


def test_sigterm_ends_an_experiment_and_every_process_it_started(tmp_path):
    # Review finding: a SIGTERM left the manager, the two workers and the resource tracker
    # running (10 minutes later), holding the caller's pipe.
    from pvf.zenoh_session import wait_until

    cmd = [sys.executable, "-m", "pvf.cli.main", "experiment", "pose-adaptation",
           "--duration", "30", "--out", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # The manager, the resource tracker and both workers (one variant each) started:
        assert wait_until(lambda: len(_children(proc.pid)) >= 4, 120.0)
        children = _children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60.0)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM and b"interrupted" in err, err
    assert wait_until(lambda: not any(_alive(c) for c in children), 30.0)
