"""Run an experiment's variants, then write summary.json, figure.png and the comparison."""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import platform
import queue
import signal
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from importlib.metadata import version as _metadata_version
from multiprocessing.managers import SyncManager
from pathlib import Path

from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from pvf import __version__
from pvf.experiments.figures import geometry_figure, pose_figure
from pvf.experiments.log import read_run
from pvf.experiments.metrics import RunMetrics, run_metrics
from pvf.experiments.runner import RunResult, run_variant
from pvf.experiments.spec import ALL_VARIANTS, ExperimentSpec, Variant, drawing_wander_gains
from pvf.interrupt import Terminated
from services.vf_engine.config import EngineConfig
from services.vf_engine.io_types import Mode


def _die_with_parent() -> None:
    """Worker initializer: on Linux, end this worker when the experiment's process dies
    (however it dies), so that no orphan system keeps running and holding its pipes."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _interrupt_on_sigterm(signum: int, frame: object) -> None:
    raise Terminated(signum)  # unwinds like Ctrl-C: the workers are then ended


def _child(args: tuple[ExperimentSpec, Variant, Path, float | None, object]) -> RunResult:
    spec, variant, out, duration, q = args

    def progress(done: int, total: int) -> None:
        q.put((variant.value, done, total))  # type: ignore[attr-defined]

    return run_variant(spec, variant, out, duration, progress)


def run_experiment(
    spec: ExperimentSpec,
    out: Path,
    duration_s: float | None = None,
    variants: Sequence[Variant] = ALL_VARIANTS,
    jobs: int = 2,
) -> dict[str, object]:
    """Run ``variants`` (``jobs`` at a time, each a whole system in its own process)."""
    out.mkdir(parents=True, exist_ok=True)
    ctx = mp.get_context("spawn")
    old = signal.signal(signal.SIGTERM, _interrupt_on_sigterm)
    try:
        results = _run_all(ctx, spec, out, duration_s, variants, jobs)
    finally:
        signal.signal(signal.SIGTERM, old)
    return summarise(spec, out, results)


def _run_all(
    ctx: mp.context.SpawnContext,
    spec: ExperimentSpec,
    out: Path,
    duration_s: float | None,
    variants: Sequence[Variant],
    jobs: int,
) -> dict[Variant, RunResult]:
    manager = SyncManager(ctx=ctx)
    manager.start(_die_with_parent)  # the progress queue's server: no orphan either
    with (
        manager,
        ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_die_with_parent) as pool,
    ):
        try:
            return _follow(pool, manager.Queue(), spec, out, duration_s, variants)
        except KeyboardInterrupt:
            # Ctrl-C or SIGTERM: do not wait for the running variants (a minute each):
            # end them (and the manager), then let the interruption through.
            pool.shutdown(wait=False, cancel_futures=True)
            for child in mp.active_children():
                child.terminate()
            raise


def _follow(
    pool: ProcessPoolExecutor,
    q: queue.Queue[tuple[str, int, int]],
    spec: ExperimentSpec,
    out: Path,
    duration_s: float | None,
    variants: Sequence[Variant],
) -> dict[Variant, RunResult]:
    """Submit every variant, show their progress, return their results."""
    futures = {v: pool.submit(_child, (spec, v, out / "logs", duration_s, q)) for v in variants}
    columns = (
        TextColumn("{task.description:<12}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeRemainingColumn(),
    )
    with Progress(*columns) as bar:
        tasks = {v.value: bar.add_task(v.value, total=1.0) for v in variants}
        while not all(f.done() for f in futures.values()):
            try:
                name, done, total = q.get(timeout=0.2)
            except queue.Empty:
                continue
            bar.update(tasks[name], completed=done / total)
        for v in variants:
            bar.update(tasks[v.value], completed=1.0)
    return {v: f.result() for v, f in futures.items()}


def summarise(
    spec: ExperimentSpec, out: Path, results: dict[Variant, RunResult]
) -> dict[str, object]:
    """Metrics of every run, the figure of ours, summary.json; returns the summary."""
    scenario = spec.load()
    paths = spec.paths(scenario)
    cfg = EngineConfig()
    limits = (cfg.tank_lower_j, cfg.tank_upper_j)
    metrics: dict[str, RunMetrics] = {}
    for v, r in results.items():
        if r.mcap is None:
            raise ValueError(f"{spec.name}/{v.value}: run without a log; nothing to summarise")
        log = read_run(r.mcap)
        m = run_metrics(log, scenario, paths, spec.switch_window_s)
        if v is Variant.NO_TANK:  # no tank: its logged energy (0) is no measurement
            m = dataclasses.replace(
                m, tank_min_j=math.nan, tank_max_j=math.nan, tank_underflows=None,
                stiffness_holds=None, stiffness_hold_s=(), stiffness_hold_start_s=(),
            )  # fmt: skip
        metrics[v.value] = m
        if v is Variant.OURS:
            draw = pose_figure if spec.mode is Mode.POSE else geometry_figure
            draw(log, scenario, paths, limits, out / "figure.png")
            run_mcap = out / "run.mcap"
            run_mcap.unlink(missing_ok=True)
            r.mcap.rename(run_mcap)
    summary: dict[str, object] = {
        "experiment": spec.name,
        "scenario": scenario.name,
        "seed": scenario.seed,
        # The geometry task's cut depends on how carefully the fixtures are drawn.
        "drawing_wander_gains": drawing_wander_gains(scenario),
        "duration_s": next(iter(results.values())).sim_s,
        "versions": _versions(),
        "runs": {
            v.value: {
                "metrics": metrics[v.value].as_dict(),
                "wall_s": round(r.wall_s, 2),
                "real_time_factor": round(r.sim_s / r.wall_s, 3),
                "lockstep_timeouts": r.stats.lockstep_timeouts,
                "rejected_commands": r.stats.rejected_commands,
                "clamped_commands": r.stats.clamped_commands,
                "watchdog_holds": r.stats.watchdog_holds,
            }
            for v, r in results.items()
        },
    }
    ours, off = metrics.get("ours"), metrics.get("no_fixture")
    if ours is not None and off is not None:
        summary["path_error_rms_reduction"] = reduction(
            ours.lateral_error_rms_m, off.lateral_error_rms_m
        )
        summary["path_error_rms_reduction_whole"] = reduction(
            ours.lateral_error_rms_whole_m, off.lateral_error_rms_whole_m
        )
    (out / "summary.json").write_text(json_text(summary))
    return summary


def reduction(with_fixture: float, without: float) -> float | None:
    """1 − with/without, or None when there is nothing to compare (a run too short to
    reach a guided window gives NaN errors; written as null, never printed as "nan %")."""
    if not (math.isfinite(with_fixture) and math.isfinite(without) and without > 0.0):
        return None
    return 1.0 - with_fixture / without


def json_text(obj: object) -> str:
    """Strict JSON of ``obj``: a number that is not finite (a metric with nothing to
    measure) is written as null, which every JSON reader takes (NaN is not JSON)."""

    def clean(v: object) -> object:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(obj), indent=2, allow_nan=False)


def _versions() -> dict[str, str]:
    import mujoco
    import numpy
    import pinocchio

    return {
        "passive_vf": __version__,
        # The package version alone could not tie a summary to the code that made it
        # (review finding): the commit, "-dirty" with uncommitted changes.
        "commit": _git_commit(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pinocchio": pinocchio.__version__,
        "mujoco": mujoco.__version__,
        "zenoh": _metadata_version("eclipse-zenoh"),
        "machine": f"{platform.machine()}, {mp.cpu_count()} cores",
    }


def _git_commit() -> str:
    """``git describe --always --dirty`` of this source tree, or "unknown" (no git, or
    not a clone: an installed wheel)."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True, text=True, timeout=5.0, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"
