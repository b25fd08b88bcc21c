"""Logs and summaries at their edges: a field never set, a topic never heard, a run too
short to compare (review findings: `pvf plot` crashed in numpy, the cut printed "nan %")."""

from __future__ import annotations

import math

import numpy as np
from typer.testing import CliRunner

from pvf.cli.main import app
from pvf.experiments.compare import compare_table
from pvf.experiments.log import read_run
from pvf.experiments.report import reduction
from pvf.keys import Keys
from pvf.mcap_log import McapLog
from pvf.messages import VFState, encode


def _vf_only_log(path, n=5):
    keys = Keys()
    log = McapLog(path, keys, {"experiment": "pose-adaptation"})
    state = dict(
        seq=0, mode="pose", phase="no_fixture", fixture_version=0, beta_space=0.0,
        beta_time=0.0, k_desired_n_per_m=0.0, k_n_per_m=0.0, stiffness_held=False,
        motion_scale=1.0, tank_energy_j=0.01, tank_underflows=0, n_points=0,
    )  # fmt: skip
    log.write(
        [
            (keys.pvf.vf_state, encode(VFState(t_s=0.005 * i, **state)), i * 5_000_000)
            for i in range(n)
        ]
    )
    log.finish()


def test_a_vector_field_never_set_and_an_empty_topic_are_n_by_3(tmp_path):
    _vf_only_log(tmp_path / "run.mcap")
    run = read_run(tmp_path / "run.mcap")
    origin = run.vf["fixture_origin_m"]
    assert origin.shape == (5, 3) and np.isnan(origin).all()  # None throughout
    assert run.master["x_m"].shape == (0, 3)  # no master state at all


def test_plot_names_the_topics_a_log_lacks(tmp_path):
    _vf_only_log(tmp_path / "run.mcap")
    res = CliRunner().invoke(app, ["plot", str(tmp_path / "run.mcap")])
    assert res.exit_code == 2
    assert "holds no master, trocar, slave states: nothing to draw" in res.output, res.output


def test_a_cut_with_nothing_to_compare_is_null_and_not_printed():
    assert reduction(math.nan, 0.3e-3) is None and reduction(0.1e-3, 0.0) is None
    assert reduction(0.15e-3, 0.3e-3) == 0.5
    summary = {
        "experiment": "pose-adaptation", "duration_s": 1.0, "seed": 1,
        "runs": {"ours": {"metrics": {}, "real_time_factor": 2.0}},
        "path_error_rms_reduction": None,
    }  # fmt: skip
    assert "cuts the RMS path error" not in compare_table([summary])
