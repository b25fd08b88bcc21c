"""Run one variant of an experiment: the whole stack over Zenoh, lockstep, logged to MCAP."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from hal.mujoco.zenoh_server import ServerStats
from pvf.experiments.spec import ExperimentSpec, Variant
from pvf.recorder import McapRecorder
from pvf.system import loopback_system
from pvf.zenoh_session import build_config

Progress = Callable[[int, int], None]  # (ticks done, ticks total)


@dataclass(frozen=True)
class RunResult:
    """What a run left behind.

    Attributes:
        variant: Which variant.
        mcap: The log of every message.
        stats: The simulator's counters.
        wall_s: Wall-clock time of the run (tick loop and start-up), [s].
        sim_s: Simulated time, [s].
    """

    variant: Variant
    mcap: Path
    stats: ServerStats
    wall_s: float
    sim_s: float


def run_variant(
    spec: ExperimentSpec,
    variant: Variant,
    out_dir: Path,
    duration_s: float | None = None,
    progress: Progress | None = None,
) -> RunResult:
    """Run ``variant`` of ``spec`` for ``duration_s`` (default: the scenario's) into ``out_dir``."""
    scenario = spec.load()
    if duration_s is not None:
        scenario = scenario.model_copy(update={"duration_s": duration_s})
    n_ticks = round(scenario.duration_s / scenario.dt_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{variant.value}.mcap"
    cfg = spec.system_config(scenario, variant)
    t0 = time.perf_counter()
    with (
        loopback_system(scenario, cfg) as (server, settings, keys),
        zenoh.open(build_config(settings)) as session,
        McapRecorder(session, keys, path, {"experiment": spec.name, "variant": variant.value}),
    ):
        every = max(1, n_ticks // 200)

        def on_tick(runner: object) -> None:
            tick = server.stats.ticks
            if progress is not None and tick % every == 0:
                progress(tick, n_ticks)

        stats = server.run(n_ticks, require=cfg.services, on_tick=on_tick)
        if progress is not None:
            progress(n_ticks, n_ticks)
    return RunResult(variant, path, stats, time.perf_counter() - t0, scenario.duration_s)
