"""``pvf sim``: the simulated dVRK, served over Zenoh on the CRTK keys."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import typer

from pvf.cli.common import (
    RT_PRIORITY,
    apply_rt_priority,
    enter_listening,
    keys_for,
    namespace_default,
    router_settings,
    stop_on_signals,
)
from pvf.cli.errors import CLIError, run_guarded


def register(app: typer.Typer) -> None:
    """Add ``sim`` to ``app``."""

    @app.command()
    def sim(
        scenario: str = typer.Option("default", help="built-in name or a scenario YAML file"),
        lockstep: bool = typer.Option(
            True,
            "--lockstep/--realtime",
            help="step with the controllers, or on the 1 kHz wall clock",
        ),
        duration: float | None = typer.Option(
            None,
            "--duration",
            min=0.001,
            max=3600.0,
            help="[s] (as a scenario's duration_s); default: the scenario's",
        ),
        listen: str = typer.Option(
            "tcp/127.0.0.1:7447", help="endpoint(s) the simulator's router listens on"
        ),
        require: str = typer.Option(
            "master,slave,trocar_sensor,vf_engine",
            help="services to wait for before tick 0 (comma-separated, or '')",
        ),
        namespace: str = typer.Option(None, help="key namespace [default: $PVF_NAMESPACE]"),
        viewer: bool = typer.Option(
            False, "--viewer", help="open the MuJoCo viewer (needs a display)"
        ),
        require_timeout: float = typer.Option(
            30.0, min=0.1, max=3600.0, help="how long to wait for --require [s]"
        ),
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """Run the simulated dVRK (MTM, PSM, phantom, trocar sensor, scripted surgeon)."""

        def body() -> None:
            apply_rt_priority(rt_priority)  # before the session: its threads inherit it
            _run(scenario, lockstep, duration, listen, require, namespace, viewer, require_timeout)

        run_guarded(body)


def _run(
    scenario: str,
    lockstep: bool,
    duration: float | None,
    listen: str,
    require: str,
    namespace: str | None,
    viewer: bool,
    require_timeout: float,
) -> None:
    from hal.mujoco.runner import SimRunner
    from hal.mujoco.scenario import load_scenario
    from hal.mujoco.zenoh_server import SimServer

    if viewer and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise CLIError("--viewer needs a display (DISPLAY is not set); run without --viewer")
    sc = load_scenario(Path(scenario) if Path(scenario).suffix else scenario)
    n_ticks = round((duration if duration is not None else sc.duration_s) / sc.dt_s)
    runner = SimRunner(sc)
    keys = keys_for(namespace if namespace is not None else namespace_default())
    wanted = required_services(require)
    # With no controllers to wait for, a lockstep sim runs free (as fast as it steps).
    with stop_on_signals() as stop, contextlib.ExitStack() as stack:
        server = enter_listening(
            stack,
            lambda: SimServer(
                runner, router_settings(listen), keys, lockstep=lockstep,
                wait_for_commands=bool(wanted),
            ),
            listen,
        )  # fmt: skip
        typer.echo(
            f"sim: scenario {sc.name!r}, {'lockstep' if lockstep else 'real time'}, "
            f"{n_ticks} ticks, listening on {listen}; waiting for {', '.join(wanted) or 'nobody'}"
        )
        if viewer:
            import mujoco.viewer

            handle = mujoco.viewer.launch_passive(runner.world.model, runner.world.data)
            stats = server.run(
                n_ticks, stop, wanted, require_timeout, on_tick=lambda r: handle.sync()
            )
            handle.close()
        else:
            stats = server.run(n_ticks, stop, wanted, require_timeout)
    typer.echo(
        f"sim: {'stopped' if stop.is_set() else 'done'}, {stats.ticks} ticks, "
        f"{stats.lockstep_timeouts} lockstep timeouts, "
        f"{stats.rejected_commands} rejected commands, {stats.watchdog_holds} watchdog holds, "
        + (
            f"{stats.crtk_holds} CRTK holds taken, {stats.crtk_holds_ignored} ignored (lockstep), "
            if stats.crtk_holds or stats.crtk_holds_ignored
            else ""
        )
        + (
            f"{stats.wall_s:.2f} s wall ({stats.real_time_factor(sc.dt_s):.2f}× real time)"
            if stats.ticks
            else "no tick stepped"
        )
        + (f"; last error: {stats.last_error}" if stats.last_error else "")
    )


def required_services(text: str) -> tuple[str, ...]:
    """The service names of ``--require`` (comma-separated), stripped and checked as the
    key chunks they are: ' slave' could never come up, and the wait timed out (review
    finding)."""
    from pvf.keys import validate_chunk

    return tuple(validate_chunk(s.strip(), "--require") for s in text.split(",") if s.strip())
