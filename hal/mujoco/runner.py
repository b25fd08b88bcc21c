"""`SimRunner`: the world with the scripted surgeon and the trocar sensor in the loop.

One tick at time t_k:
  1. the surgeon's hand force from the handle at t_k → applied to the MTM handle;
  2. the optional controller callback reads the devices (state at t_k) and writes commands;
  3. the world steps to t_{k+1};
  4. the trocar sensor samples the contact force of that step (reading stamped t_{k+1});
  5. the ground truth is recorded (if asked).
Lockstep: as fast as possible, deterministic for a given scenario seed. Real time: one tick
per wall-clock period (`RealTimeClock`). No Zenoh here: a sim server wraps this.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from hal.lifecycle import Lifecycle
from hal.mujoco.clock import RealTimeClock, TimingStats
from hal.mujoco.devices import SimArm, SimFootPedals, SimForceSensor
from hal.mujoco.scenario import Scenario
from hal.mujoco.sensor import TrocarSensorModel
from hal.mujoco.surgeon import ScriptedSurgeon
from hal.mujoco.truth import GroundTruth, TruthLog, snapshot
from hal.mujoco.world import SimWorld

Controller = Callable[["SimRunner"], object]  # its return value is ignored


class SimRunner(Lifecycle):
    """Steps a `SimWorld` with its surgeon, sensor and devices.

    Attributes:
        world, surgeon, sensor: the simulation parts.
        mtm, psm, force_sensor, pedals: the devices (`hal.interfaces` protocols); connect
            them (or the runner: `with runner:`) before commanding.
        truth_log: ground truth of t = 0 and of each of the first `record_ticks` ticks
            (when > 0), else None.
    """

    def __init__(
        self, scenario: Scenario, world: SimWorld | None = None, *, record_ticks: int = 0
    ) -> None:
        self.scenario = scenario
        self.world = world if world is not None else SimWorld(scenario)
        dt = self.world.dt_s
        sensor_seed, surgeon_seed = np.random.SeedSequence(scenario.seed).spawn(2)
        self.sensor = TrocarSensorModel(scenario.sensor, dt, np.random.default_rng(sensor_seed))
        self.surgeon = ScriptedSurgeon(scenario.surgeon, dt, np.random.default_rng(surgeon_seed))
        self.mtm = SimArm(self.world, scenario.mtm.name)
        self.psm = SimArm(self.world, scenario.psm.name)
        self.force_sensor = SimForceSensor(self.sensor)
        self.pedals = SimFootPedals(self.surgeon)
        self.truth_log = TruthLog(record_ticks + 1) if record_ticks > 0 else None
        self._sense_and_record()

    # --- devices -------------------------------------------------------------------------

    @property
    def devices(self) -> tuple[SimArm, SimArm, SimForceSensor, SimFootPedals]:
        return self.mtm, self.psm, self.force_sensor, self.pedals

    def connect(self) -> None:
        for device in self.devices:
            device.connect()

    def close(self) -> None:
        for device in self.devices:
            device.close()

    # --- stepping ------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.world.time_s

    def tick(self, controller: Controller | None = None) -> None:
        """One tick (see the module docstring)."""
        world = self.world
        world.set_hand_force(self.surgeon.update(world.time_s, world.mtm.tool_position_in_base()))
        if controller is not None:
            controller(self)
        world.step()
        self.sensor.update(world.contact_force_n, world.time_s)
        if self.truth_log is not None:
            self.truth_log.record(world, self.surgeon, self.sensor)

    def run_lockstep(self, n_ticks: int, controller: Controller | None = None) -> None:
        """n_ticks ticks as fast as possible."""
        for _ in range(n_ticks):
            self.tick(controller)

    def run_realtime(
        self,
        n_ticks: int,
        controller: Controller | None = None,
        clock: RealTimeClock | None = None,
        stop: threading.Event | None = None,
        on_tick: Callable[[SimRunner], None] | None = None,
    ) -> TimingStats:
        """n_ticks ticks (or until ``stop`` is set), one per period of the wall clock
        (default dt_s), ``on_tick`` after each; returns the loop's timing."""
        clock = clock if clock is not None else RealTimeClock(self.world.dt_s)
        clock.start()
        for _ in range(n_ticks):
            if stop is not None and stop.is_set():
                break
            clock.wait_next()
            self.tick(controller)
            if on_tick is not None:
                on_tick(self)
        return clock.stats()

    def reset(self) -> None:
        """Back to t = 0 (devices keep their connection; noise streams continue)."""
        self.world.reset()
        self.surgeon.reset()
        if self.truth_log is not None:
            self.truth_log.count = 0
        for arm in (self.mtm, self.psm):
            if arm.connected:
                arm.close()
                arm.connect()
        self._sense_and_record()

    def _sense_and_record(self) -> None:
        self.sensor.reset(self.world.contact_force_n, self.world.time_s)
        if self.truth_log is not None:
            self.truth_log.record(self.world, self.surgeon, self.sensor)

    def truth(self) -> GroundTruth:
        """The ground truth now."""
        return snapshot(self.world, self.surgeon, self.sensor)
