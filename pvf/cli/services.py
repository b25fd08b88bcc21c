"""``pvf master | slave | trocar | vf | sim | router``: one service in this process."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import typer
from pydantic import BaseModel

from pvf.cli.common import (
    RT_PRIORITY,
    apply_rt_priority,
    client_settings,
    enter_listening,
    keys_for,
    load_config,
    namespace_default,
    router_settings,
    serve_until_interrupted,
    zenoh_reason,
)
from pvf.cli.errors import CLIError, run_guarded

CONNECT = typer.Option(
    None, "--connect", help="router endpoint(s) [default: $PVF_ZENOH or tcp/127.0.0.1:7447]"
)
NAMESPACE = typer.Option(None, "--namespace", help="key namespace [default: $PVF_NAMESPACE]")
CONFIG = typer.Option(None, "--config", exists=False, help="service config (YAML)")
LOCKSTEP = typer.Option(False, "--lockstep/--realtime", help="wait for the simulator's ticks")


def register(app: typer.Typer) -> None:
    """Add the service verbs to ``app``."""

    @app.command()
    def master(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        config: Path = CONFIG,
        lockstep: bool = LOCKSTEP,
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """MTM impedance rendering and fixture force (1 kHz)."""
        from services.master.core import MasterConfig
        from services.master.node import MasterService, mtm_description

        def body() -> None:
            cfg = load_config(MasterConfig, config)
            mtm_description(cfg.arm_model)  # a wrong model is refused before connecting
            _serve_with(MasterService, cfg, connect, namespace, lockstep, rt_priority)

        run_guarded(body)

    @app.command()
    def slave(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        config: Path = CONFIG,
        lockstep: bool = LOCKSTEP,
        scenario: str = typer.Option(
            None, help="take the arms' registration R_sm from this simulated scenario"
        ),
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """PSM teleoperation: scale, clutch, alignment, IK (1 kHz)."""
        from services.slave.node import SlaveConfig, SlaveService

        def load() -> SlaveConfig:
            cfg = _restarted(
                load_config(SlaveConfig, config),
                lambda n: (
                    f"slave: restart {n}: the clutch state is unknown; the PSM holds "
                    "until the clutch pedal is pressed, released or tapped"
                ),
            )
            if scenario is None:
                if "rotation_slave_from_master" not in cfg.model_fields_set:
                    # The identity would be taken for a registration: on a real dVRK the
                    # PSM would then move in directions unrelated to the camera view.
                    raise CLIError(
                        "slave: no master-to-slave registration; give --scenario NAME "
                        "(the simulated arms') or rotation_slave_from_master in --config "
                        "(R_sm, row-major, from the dVRK console's base frames)"
                    )
                return cfg
            from hal.mujoco.runner import SimRunner
            from hal.mujoco.scenario import load_scenario
            from pvf.system import slave_config_for

            return slave_config_for(SimRunner(load_scenario(scenario)), cfg)

        run_guarded(
            lambda: _serve_with(SlaveService, load(), connect, namespace, lockstep, rt_priority)
        )

    @app.command()
    def trocar(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        config: Path = CONFIG,
        lockstep: bool = LOCKSTEP,
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """Trocar force: tare, filter, contact detection."""
        from services.trocar_sensor.config import TrocarConfig
        from services.trocar_sensor.node import TrocarService

        def body() -> None:
            # (The tool may be in tissue: a tare now would learn its force as the bias.)
            cfg = _restarted(
                load_config(TrocarConfig, config),
                lambda n: (
                    f"trocar_sensor: restart {n}: no bias is known; no contact is "
                    "reported (no points recorded) until `pvf tare` with the tool free"
                ),
            )
            _serve_with(TrocarService, cfg, connect, namespace, lockstep, rt_priority)

        run_guarded(body)

    @app.command()
    def vf(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        config: Path = CONFIG,
        lockstep: bool = LOCKSTEP,
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """The VF engine (200 Hz): fitting, adaptation, shaping, tank."""
        from services.vf_engine.node import EngineNodeConfig, EngineService
        from services.vf_engine.tank import EnergyTank

        def body() -> None:
            cfg = load_config(EngineNodeConfig, config)
            restarts = _supervisor_restarts()
            if restarts:
                # Said, not hidden: the new engine goes on from its predecessor's tank as
                # the master kept it (MasterState.engine_tank_j); if the master restarted
                # too, that tank is lost and it starts at the floor, not full.
                cfg = cfg.model_copy(update={"restarted": True})
                e = cfg.engine
                lost = EnergyTank(params=e.tank, law=e.tank_law)
                lost.inherit_lost()  # as VFEngineCore does with no predecessor's tank
                typer.echo(
                    f"vf_engine: restart {restarts}: the tank goes on from the last engine's, "
                    "as the master kept it; if the master restarted too, it starts at "
                    f"{lost.energy_j * 1e3:g} mJ",
                    err=True,
                )
            _serve_with(EngineService, cfg, connect, namespace, lockstep, rt_priority)

        run_guarded(body)

    @app.command()
    def watchdog(
        connect: str = CONNECT,
        namespace: str = NAMESPACE,
        config: Path = CONFIG,
        rt_priority: int | None = RT_PRIORITY,
    ) -> None:
        """Robot side: hold an arm whose command stream stops, or whose producer's
        liveliness goes (CRTK hold; the dVRK itself keeps the last command)."""
        import logging

        from hal.dvrk.watchdog_service import WatchdogConfig, WatchdogService

        logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
        run_guarded(
            lambda: _serve(
                WatchdogService, WatchdogConfig, connect, namespace, config, False, rt_priority
            )
        )

    @app.command()
    def router(
        listen: str = typer.Option("tcp/127.0.0.1:7447", help="endpoint(s) to listen on"),
    ) -> None:
        """A Zenoh router for the services (use zenohd for production deployments)."""
        import zenoh

        from pvf.zenoh_session import build_config

        def body() -> None:
            with contextlib.ExitStack() as stack:
                config = build_config(router_settings(listen))
                enter_listening(stack, lambda: zenoh.open(config), listen)
                typer.echo(f"router listening on {listen}; Ctrl-C to stop")
                serve_until_interrupted(lambda stop: stop.wait())

        run_guarded(body)


def _serve(service, model, connect, namespace, config, lockstep, rt_priority) -> None:  # type: ignore[no-untyped-def]
    _serve_with(service, load_config(model, config), connect, namespace, lockstep, rt_priority)


_C = TypeVar("_C", bound=BaseModel)


def _restarted(cfg: _C, say: Callable[[str], str]) -> _C:
    """``cfg`` marked ``restarted`` if the compose supervisor restarted this service
    ($PVF_RESTARTS), and what that means said on stderr (``say`` of the count)."""
    restarts = _supervisor_restarts()
    if not restarts:
        return cfg
    typer.echo(say(restarts), err=True)
    return cfg.model_copy(update={"restarted": True})


def _supervisor_restarts() -> str:
    """How often the compose supervisor restarted this service ($PVF_RESTARTS), or ""."""
    restarts = os.environ.get("PVF_RESTARTS", "")
    valid = restarts.isascii() and restarts.isdigit() and len(restarts) <= 18  # (int64)
    if restarts and not valid:  # (taken for a restart, or int() failing: fuzz findings)
        raise CLIError(f"PVF_RESTARTS={restarts!r}: valid: a count of restarts, an integer >= 0")
    return "" if restarts in ("", "0") or int(restarts) == 0 else restarts


def _serve_with(service, cfg, connect, namespace, lockstep, rt_priority) -> None:  # type: ignore[no-untyped-def]
    from pvf.service import run_service

    apply_rt_priority(rt_priority)  # before the session: its threads inherit it

    settings = client_settings(connect)
    keys = keys_for(namespace if namespace is not None else namespace_default())
    try:
        serve_until_interrupted(run_service, service, settings, keys, config=cfg, lockstep=lockstep)
    except Exception as exc:  # zenoh raises its own error type on a failed open
        if type(exc).__name__ == "ZError":
            raise CLIError(
                f"cannot reach Zenoh at {', '.join(settings.connect)}: {zenoh_reason(exc)}"
            ) from None
        raise
