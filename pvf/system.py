"""The whole system in one process: a loopback router, the four services and the simulator.

Every service runs in its own thread with its own Zenoh session, exactly as it would in
its own process, so this exercises the real wire path; it is what the integration tests
and the in-process experiments use. ``deploy/`` runs the same nodes as processes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hal.mujoco.runner import SimRunner
from hal.mujoco.scenario import Scenario
from hal.mujoco.zenoh_server import ServerStats, SimServer
from pvf.keys import Keys
from pvf.zenoh_session import (
    ZenohSettings,
    free_loopback_port,
    loopback_client_settings,
    loopback_router_settings,
)
from services.master.core import MasterConfig
from services.master.node import run_master
from services.slave.node import SlaveConfig, run_slave
from services.trocar_sensor.core import TrocarConfig
from services.trocar_sensor.node import run_trocar
from services.vf_engine.node import EngineNodeConfig, run_vf_engine

SERVICES = ("master", "slave", "trocar_sensor", "vf_engine")


class SystemConfig(BaseModel):
    """Configuration of every service, typed; the scenario supplies the registration."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    namespace: str = ""
    lockstep: bool = True
    master: MasterConfig = MasterConfig()
    slave: SlaveConfig = SlaveConfig()
    trocar: TrocarConfig = TrocarConfig()
    engine: EngineNodeConfig = EngineNodeConfig()
    services: tuple[str, ...] = Field(SERVICES, description="which services to start")


def slave_config_for(runner: SimRunner, base: SlaveConfig) -> SlaveConfig:
    """The slave configuration with the simulated arms' registration R_sm."""
    R = runner.world.rotation_psm_base_from_mtm_base()
    return base.model_copy(update={"rotation_slave_from_master": tuple(np.asarray(R).reshape(9))})


@dataclass
class ServiceThreads:
    """Service threads sharing one stop event."""

    stop: threading.Event = field(default_factory=threading.Event)
    threads: list[threading.Thread] = field(default_factory=list)
    errors: list[BaseException] = field(default_factory=list)

    def start(
        self, name: str, target: Callable[..., None], *args: object, **kwargs: object
    ) -> None:
        ready = threading.Event()

        def body() -> None:
            try:
                target(*args, stop=self.stop, ready=ready, **kwargs)
            except BaseException as exc:  # surfaced by join(); a dead service must not hide
                self.errors.append(exc)
                ready.set()

        th = threading.Thread(target=body, name=f"pvf-{name}", daemon=True)
        th.start()
        self.threads.append(th)
        if not ready.wait(30.0):
            raise TimeoutError(f"service {name} did not start within 30 s")

    def join(self, timeout_s: float = 10.0) -> None:
        self.stop.set()
        for th in self.threads:
            th.join(timeout_s)
        if self.errors:
            raise RuntimeError(f"a service failed: {self.errors[0]!r}") from self.errors[0]


def start_services(
    settings: ZenohSettings, keys: Keys, cfg: SystemConfig, runner: SimRunner, which: Sequence[str]
) -> ServiceThreads:
    """Start the named services in threads and wait until each has subscribed."""
    st = ServiceThreads()
    lk = cfg.lockstep
    table: dict[str, tuple[Callable[..., None], dict[str, object]]] = {
        "trocar_sensor": (run_trocar, {"config": cfg.trocar}),
        "master": (run_master, {"config": cfg.master}),
        "slave": (run_slave, {"config": slave_config_for(runner, cfg.slave)}),
        "vf_engine": (run_vf_engine, {"config": cfg.engine}),
    }
    for name in which:
        fn, kwargs = table[name]
        st.start(name, fn, settings, keys, lockstep=lk, **kwargs)
    return st


@contextmanager
def loopback_system(
    scenario: Scenario, cfg: SystemConfig | None = None
) -> Iterator[tuple[SimServer, ZenohSettings, Keys]]:
    """A router on a free loopback port, the services running, and a sim server ready."""
    cfg = cfg or SystemConfig()
    keys = Keys(namespace=cfg.namespace)
    port = free_loopback_port()
    runner = SimRunner(scenario)
    # The simulator is the router: every service is one hop from it, none from each other
    # on the 1 kHz path (SPEC §8: keep the lockstep hops few and parallel).
    with SimServer(runner, loopback_router_settings(port), keys, lockstep=cfg.lockstep) as server:
        settings = loopback_client_settings(port)
        threads = start_services(settings, keys, cfg, runner, cfg.services)
        try:
            yield server, settings, keys
        finally:
            threads.join()


def run_system(scenario: Scenario, n_ticks: int, cfg: SystemConfig | None = None) -> ServerStats:
    """Run ``n_ticks`` of the whole system in this process; returns the simulator's counters."""
    cfg = cfg or SystemConfig()
    with loopback_system(scenario, cfg) as (server, _, _):
        return server.run(n_ticks, require=cfg.services)
