"""Run one variant of an experiment: the whole stack over Zenoh, lockstep, logged to MCAP."""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import zenoh

from hal.mujoco.scenario import Scenario
from hal.mujoco.zenoh_server import ServerStats
from pvf.experiments.spec import ExperimentSpec, Variant
from pvf.mcap_log_process import McapLogError
from pvf.recorder import McapRecorder
from pvf.system import Scheduler, SystemConfig, loopback_system
from pvf.zenoh_session import build_config

Progress = Callable[[int, int], None]  # (ticks done, ticks total)


class ExperimentRunError(RuntimeError):
    """A run that is not the experiment: the lockstep missed commands (see its counters),
    or its log is incomplete."""


@dataclass(frozen=True)
class RunResult:
    """What a run left behind.

    Attributes:
        variant: Which variant.
        mcap: The log of every message (None: not recorded).
        stats: The simulator's counters.
        wall_s: Wall-clock time of the run (tick loop and start-up), [s].
        sim_s: Simulated time, [s].
    """

    variant: Variant
    mcap: Path | None
    stats: ServerStats
    wall_s: float
    sim_s: float


def run_variant(
    spec: ExperimentSpec,
    variant: Variant,
    out_dir: Path,
    duration_s: float | None = None,
    progress: Progress | None = None,
    *,
    record: bool = True,
    scheduler: Scheduler = "auto",
) -> RunResult:
    """Run ``variant`` of ``spec`` for ``duration_s`` (default: the scenario's) into ``out_dir``.

    ``record``: log every message to ``<variant>.mcap`` (off only for benchmarks);
    ``scheduler``: see :attr:`pvf.system.SystemConfig.scheduler`.
    """
    scenario = spec.load()
    if duration_s is not None:
        scenario = scenario.model_copy(update={"duration_s": duration_s})
    n_ticks = round(scenario.duration_s / scenario.dt_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{variant.value}.mcap"
    base = spec.system_config(scenario, variant)
    # Validated (model_copy would skip the check that the scheduler fits the system).
    cfg = SystemConfig.model_validate({**dict(base), "scheduler": scheduler})
    t0 = time.perf_counter()
    try:
        stats = _run(spec, variant, scenario, cfg, path, n_ticks, progress, record)
    except McapLogError as e:
        raise ExperimentRunError(f"{spec.name}/{variant.value}: {e}") from e
    wall_s = time.perf_counter() - t0
    return RunResult(variant, path if record else None, stats, wall_s, scenario.duration_s)


def _run(
    spec: ExperimentSpec,
    variant: Variant,
    scenario: Scenario,
    cfg: SystemConfig,
    path: Path,
    n_ticks: int,
    progress: Progress | None,
    record: bool,
) -> ServerStats:
    meta = {"experiment": spec.name, "variant": variant.value, "seed": str(scenario.seed)}
    with loopback_system(scenario, cfg) as (server, settings, keys), ExitStack() as stack:
        # On the services' shared session the recorder is one more local subscriber: no
        # loopback TCP, no thread hand-off per sample (that cost as much as the system).
        shared = server.node.session if server.node.borrowed else None
        session = shared or stack.enter_context(zenoh.open(build_config(settings)))
        recorder = McapRecorder(session, keys, path, meta, direct=shared is not None)
        if record:
            stack.enter_context(recorder)
        every = max(1, n_ticks // 200)

        def on_tick(runner: object) -> None:
            tick = server.stats.ticks
            if progress is not None and tick % every == 0:
                progress(tick, n_ticks)

        stats = server.run(n_ticks, require=cfg.services, on_tick=on_tick)
        if progress is not None:
            progress(n_ticks, n_ticks)
    if recorder.overflows:
        raise ExperimentRunError(
            f"{spec.name}/{variant.value}: the recorder's queue filled {recorder.overflows} "
            "times; the log may miss messages"
        )
    if stats.lockstep_timeouts:
        raise ExperimentRunError(
            f"{spec.name}/{variant.value}: {stats.lockstep_timeouts} ticks without their "
            f"command (last: {stats.last_error}); the run is not the scripted experiment"
        )
    return stats
