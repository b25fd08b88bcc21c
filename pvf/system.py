"""The whole system in one process: a loopback router, the four services and the simulator.

It is what the integration tests and the in-process experiments use; ``deploy/`` runs the
same nodes as processes. Two transports (:attr:`SystemConfig.transport`):

- ``"shared_session"`` (default): the simulator and every service share one router
  session, and Zenoh delivers their samples in process (no TCP, no per-subscriber Python
  thread); the CRTK payloads one service encoded decode from memory in the next
  (:mod:`hal.crtk.recent`); the Python threads share one CPU (:mod:`pvf.affinity`). The
  fastest lockstep; clients (recorder, CLI, tests) still connect over TCP and get the
  same bytes.
- ``"sessions"``: each service opens its own client session to the simulator's router
  over loopback TCP and parses every payload, exactly as in separate processes: the real
  wire path.

Two schedulers (:attr:`SystemConfig.scheduler`): a thread per service, or, for the
shared-session lockstep (the default there), every service stepped on the simulator's
thread in causal order (:mod:`pvf.cooperative`). All combinations give the same lockstep
run: the lockstep is deterministic whatever the timing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hal.crtk import recent
from hal.mujoco.runner import SimRunner
from hal.mujoco.scenario import Scenario
from hal.mujoco.zenoh_server import ServerStats, SimServer
from pvf.affinity import one_free_cpu, pinned
from pvf.cooperative import CooperativeServices
from pvf.keys import Keys
from pvf.service import ServiceClass, run_service
from pvf.zenoh_session import (
    ZenohSettings,
    free_loopback_port,
    loopback_client_settings,
    loopback_router_settings,
    open_session,
)
from services.master.core import MasterConfig
from services.master.node import MasterService
from services.slave.node import SlaveConfig, SlaveService
from services.trocar_sensor.config import TrocarConfig
from services.trocar_sensor.node import TrocarService
from services.vf_engine.node import EngineNodeConfig, EngineService

SERVICES = ("master", "slave", "trocar_sensor", "vf_engine")
Transport = Literal["shared_session", "sessions"]
Scheduler = Literal["auto", "threads", "cooperative"]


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
    transport: Transport = Field(
        "shared_session",
        description="shared_session: one in-process session for the sim and every service "
        "(fast lockstep); sessions: a client session per service over loopback TCP",
    )
    scheduler: Scheduler = Field(
        "auto",
        description="cooperative: the services step on the simulator's thread in causal "
        "order (lockstep with shared_session only; pvf.cooperative); threads: a thread "
        "per service; auto: cooperative where it applies, else threads",
    )
    cpu: int | Literal["auto"] | None = Field(
        "auto",
        description="shared_session: the one CPU of the system's Python threads "
        "(pvf.affinity); auto: the caller's, or one no other system here holds; None: any",
    )

    @field_validator("services")
    @classmethod
    def _known_services(cls, names: tuple[str, ...]) -> tuple[str, ...]:
        unknown = sorted(set(names) - set(SERVICES))
        if unknown:
            raise ValueError(f"unknown services {unknown}; valid: {', '.join(SERVICES)}")
        return names

    @model_validator(mode="after")
    def _spring_caps_agree(self) -> SystemConfig:
        # The engine gates a stiffness rise by the spring energy it predicts with its own
        # force cap; a master saturating later renders more energy than the tank was
        # asked to cover (the tank then accounts it, but may fall below ε).
        master_n = self.master.max_spring_force_n
        engine_n = self.engine.engine.max_spring_force_n
        if master_n > engine_n:
            raise ValueError(
                f"master.max_spring_force_n ({master_n:g} N) exceeds "
                f"engine.engine.max_spring_force_n ({engine_n:g} N); valid: master's <= "
                "engine's (the tank budgets the spring with the engine's cap)"
            )
        return self

    @model_validator(mode="after")
    def _scheduler_applies(self) -> SystemConfig:
        if self.scheduler == "cooperative" and not (
            self.lockstep and self.transport == "shared_session"
        ):
            raise ValueError(
                "scheduler 'cooperative' needs lockstep = True and transport "
                f"'shared_session' (got lockstep = {self.lockstep}, transport = "
                f"{self.transport!r}); valid otherwise: 'auto', 'threads'"
            )
        return self

    @property
    def cooperative(self) -> bool:
        """Whether the services step on the simulator's thread (see ``scheduler``)."""
        if self.scheduler == "auto":
            return self.lockstep and self.transport == "shared_session"
        return self.scheduler == "cooperative"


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
        self,
        name: str,
        target: Callable[..., None],
        *args: object,
        **kwargs: object,
    ) -> None:
        """Run ``target(*args, stop=, ready=, **kwargs)`` in a thread; wait until ready."""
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
    settings: ZenohSettings,
    keys: Keys,
    cfg: SystemConfig,
    runner: SimRunner,
    which: Sequence[str],
    session: zenoh.Session | None = None,
) -> ServiceThreads:
    """Start the named services in threads and wait until each has subscribed.

    With ``session`` every service borrows it; else each opens its own from ``settings``.
    """
    st = ServiceThreads()
    table = service_table(cfg, runner)
    for name in which:
        service, config = table[name]
        st.start(
            name,
            run_service,
            service,
            settings,
            keys,
            config=config,
            lockstep=cfg.lockstep,
            session=session,
        )
    return st


def service_table(cfg: SystemConfig, runner: SimRunner) -> dict[str, tuple[ServiceClass, object]]:
    """Each service's class and configuration (the slave's with the simulated arms'
    registration), by name."""
    return {
        "trocar_sensor": (TrocarService, cfg.trocar),
        "master": (MasterService, cfg.master),
        "slave": (SlaveService, slave_config_for(runner, cfg.slave)),
        "vf_engine": (EngineService, cfg.engine),
    }


@contextmanager
def loopback_system(
    scenario: Scenario, cfg: SystemConfig | None = None
) -> Iterator[tuple[SimServer, ZenohSettings, Keys]]:
    """A router on a free loopback port, the services running, and a sim server ready.

    The yielded settings are those of a client of the router (for probes, recorders, CLI).
    """
    cfg = cfg or SystemConfig()
    keys = Keys(namespace=cfg.namespace)
    port = free_loopback_port()
    runner = SimRunner(scenario)
    router = loopback_router_settings(port)
    settings = loopback_client_settings(port)
    # The simulator is the router: every service is one hop from it, none from each other
    # on the 1 kHz path (SPEC §8: keep the lockstep hops few and parallel).
    if cfg.transport == "sessions":
        with SimServer(runner, router, keys, lockstep=cfg.lockstep) as server:
            threads = start_services(settings, keys, cfg, runner, cfg.services)
            try:
                yield server, settings, keys
            finally:
                threads.join()
        return
    with (
        recent.sharing(),  # in one process: what a service encoded, the next need not parse
        open_session(router) as session,  # (its Zenoh threads are not pinned)
        # The GIL serialises the threads anyway: spare them cross-CPU hand-offs.
        one_free_cpu() if cfg.cpu == "auto" else pinned(cfg.cpu),
        SimServer(
            runner, router, keys, lockstep=cfg.lockstep, session=session, polled=cfg.cooperative
        ) as server,
    ):
        if cfg.cooperative:
            table = service_table(cfg, runner)
            chosen = {name: table[name] for name in cfg.services}
            with CooperativeServices(session, keys, chosen) as services:
                # The commands are produced on this very thread before the sim applies
                # them: waiting for a missing one could only stall (it is counted).
                timeout_s, server.command_timeout_s = server.command_timeout_s, 0.0
                server.after_publish = services.step
                try:
                    yield server, settings, keys
                finally:
                    server.after_publish = None
                    server.command_timeout_s = timeout_s
            return
        threads = start_services(settings, keys, cfg, runner, cfg.services, session)
        try:
            yield server, settings, keys
        finally:
            threads.join()  # before the session closes: the services still use it


def run_system(scenario: Scenario, n_ticks: int, cfg: SystemConfig | None = None) -> ServerStats:
    """Run ``n_ticks`` of the whole system in this process; returns the simulator's counters."""
    cfg = cfg or SystemConfig()
    with loopback_system(scenario, cfg) as (server, _, _):
        return server.run(n_ticks, require=cfg.services)
