"""Real-time factor of a paper experiment on the whole in-process system (SPEC §6: a 70 s
experiment in lockstep with every service over Zenoh ≥ 2× faster than real time).

    python bench/experiment_speed.py [--seconds 20] [--experiment geometry-adaptation]
                                     [--repeats 2]

Rows: the ``ours`` variant of the experiment, exactly as ``pvf experiment`` runs it (the
MCAP recorder on, shared session, the services stepped on the simulator's thread), then
the same with a thread per service, and without the recorder; each the best of
``--repeats`` runs of ``--seconds`` simulated seconds (tick loop only, start-up left out).
The reference, measured in the same run: the bare ``SimRunner.tick`` (world, surgeon,
sensor, no services, no Zenoh), the floor any system of this simulator can reach.
CPU per tick is this process's user + system time over the whole run (start-up
included). On 2 cores the figures depend on whatever else runs: the load average is
printed; run it on a quiet machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import argparse
import resource
import tempfile
import time
from pathlib import Path

from hal.mujoco import SimRunner
from pvf.experiments.runner import run_variant
from pvf.experiments.spec import EXPERIMENTS, ExperimentSpec, Variant
from pvf.system import Scheduler

TARGET = 2.0  # × real time, SPEC §6


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _run(spec: ExperimentSpec, seconds: float, scheduler: Scheduler, record: bool) -> tuple:
    """(real-time factor, CPU per tick [µs]) of one run's tick loop (CPU: whole run)."""
    with tempfile.TemporaryDirectory(prefix="pvf_bench_") as out:
        cpu0 = _cpu_s()
        result = run_variant(
            spec, Variant.OURS, Path(out), seconds, record=record, scheduler=scheduler
        )
        cpu = _cpu_s() - cpu0
    return seconds / result.stats.wall_s, cpu / result.stats.ticks * 1e6


def _bare(spec: ExperimentSpec, seconds: float) -> float:
    runner = SimRunner(spec.load())
    runner.connect()
    n = round(seconds / runner.world.dt_s)
    t0 = time.perf_counter()
    for _ in range(n):
        runner.tick()
    wall = time.perf_counter() - t0
    runner.close()
    return seconds / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated [s] per run")
    parser.add_argument("--experiment", default="geometry-adaptation", choices=sorted(EXPERIMENTS))
    parser.add_argument("--repeats", type=int, default=2, help="runs per row (best kept)")
    args = parser.parse_args()
    spec = EXPERIMENTS[args.experiment]
    print(f"load average {os.getloadavg()[0]:.2f}; {args.experiment}, {args.seconds:g} s simulated")
    bare = _bare(spec, args.seconds)
    print(f"{'row':44s} {'× real time':>11s} {'CPU µs/tick':>12s} {'/ bare':>7s}")
    print(f"{'bare SimRunner.tick (reference)':44s} {bare:11.2f} {'':>12s} {1.0:7.2f}")
    rows = (
        ("as pvf experiment runs it (cooperative, recorder)", "cooperative", True),
        ("a thread per service, recorder", "threads", True),
        ("cooperative, no recorder", "cooperative", False),
    )
    results = []
    for label, scheduler, record in rows:
        best = max(
            (_run(spec, args.seconds, scheduler, record) for _ in range(args.repeats)),
            key=lambda r: r[0],
        )
        results.append(best)
        print(f"{label:44s} {best[0]:11.2f} {best[1]:12.0f} {best[0] / bare:7.3f}")
    first = results[0]
    verdict = "meets" if first[0] >= TARGET else "misses"
    print(f"experiment as run: {first[0]:.2f}× real time — {verdict} the ≥ {TARGET:g}× target")


if __name__ == "__main__":
    main()
