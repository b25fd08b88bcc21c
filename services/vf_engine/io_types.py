"""Typed inputs and outputs of one VF engine tick (pure data, no I/O)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from services.slave.teleop_map import TeleopMap
from services.vf_engine.port import PortReport

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]


class Mode(StrEnum):
    """Operating modes of SPEC §3.6."""

    OFF = "off"
    POSE = "pose"
    GEOMETRY = "geometry"


class Phase(StrEnum):
    """Where the engine is in its fixture life cycle."""

    NO_FIXTURE = "no_fixture"
    RECORDING = "recording"  # geometry mode, pedal held
    SWITCHING = "switching"  # waiting for zero stiffness before changing fixture
    ACTIVE = "active"


@dataclass(frozen=True)
class EngineInputs:
    """Everything one VF tick needs; the caller owns the clock.

    Attributes:
        t_s: Time of this tick, in [s] (the simulator's or the robot's clock).
        mode: Requested mode.
        coag_pressed: Coag pedal held (hold-to-redraw in geometry mode).
        master: The newest port report of the master (running sums; see ``port.py``).
        master_velocity_m_per_s: Newest handle velocity (3,), master frame, in [m/s].
        slave_tip_m: Slave tool-tip position (3,), slave frame, in [m].
        contact: Tool–tissue interaction detected (‖f‖ > δ, debounced).
        contact_force_n: Tissue force on the tool (3,), slave frame, in [N].
        teleop: The current master ↔ slave map.
        inputs_fresh: False when any input stream is stale: no fixture force is then computed.
        master_rendering: False while the master reports that it is not rendering a fresh
            command (its watchdog is fading the fixture out, or it has none yet). The
            engine then starts again from zero stiffness, so that when commands reach the
            master again the fixture fades back in instead of stepping to the stiffness
            the engine last asked for (the master faded, the tank may have discarded
            the energy that released).
        master_cut_stiffness_n_per_m: The least stiffness the master rendered since its
            last report on a tick its joints cut the fixture (or the cut's cap held it),
            in [N/m]; inf: no such tick. The engine then asks no more for a while
            (``saturation_cap.py``), so that the cut ending is a stiffness increase its
            tank gates rather than a step it cannot see.
        predecessor_tank_j: The tank energy in [J] of the engine that ran before this one,
            as the master kept it from its last command (``None``: no engine ran before).
            Taken once, at the first report: a restarted engine goes on from it rather
            than from a full tank.
    """

    t_s: float
    mode: Mode
    coag_pressed: bool
    master: PortReport
    master_velocity_m_per_s: Vec3
    slave_tip_m: Vec3
    contact: bool
    contact_force_n: Vec3
    teleop: TeleopMap
    inputs_fresh: bool = True
    master_rendering: bool = True
    master_cut_stiffness_n_per_m: float = math.inf
    predecessor_tank_j: float | None = None


@dataclass(frozen=True)
class FixtureCommand:
    """What the master renders until the next command: f = k P (x_d − x) − d P ẋ, with
    d = max(2 sqrt(m k), ``damping_n_s_per_m``) (render.py).

    Attributes:
        t_s: Time the command was computed, in [s].
        x_d_m: Attraction point (3,), master frame, in [m].
        projector: P (3, 3) onto the constrained axes, master frame.
        stiffness_n_per_m: k in [N/m].
        damping_n_s_per_m: The least damping d on the constrained axes, in [N s/m]:
            critical 2 sqrt(m k), or the tank's charging damper while it holds the
            stiffness (charging.py). The master takes it from a fresh command
            only, and no more than critical at its largest stiffness.
    """

    t_s: float
    x_d_m: Vec3
    projector: Mat3
    stiffness_n_per_m: float
    damping_n_s_per_m: float

    @property
    def K(self) -> Mat3:
        """K_vf = k P (3, 3) in [N/m]."""
        return self.stiffness_n_per_m * self.projector

    @property
    def D(self) -> Mat3:
        """D_vf = d P (3, 3) in [N s/m]."""
        return self.damping_n_s_per_m * self.projector


@dataclass(frozen=True)
class EngineState:
    """Telemetry of one tick (no arrays the size of the point set)."""

    t_s: float
    mode: Mode
    phase: Phase
    fixture_version: int
    s_nearest: float
    distance_m: float  # constrained distance ρ, master space
    beta_space: float
    beta_time: float
    k_desired_n_per_m: float
    k_n_per_m: float
    stiffness_held: bool  # the tank held or lowered the stiffness this tick
    motion_scale: float  # fraction of the pose-tracking step the tank allowed
    tank_energy_j: float
    tank_underflows: int
    n_points: int
    last_error: str
    # The tank once this tick's command has paid for the spring it renders, [J]: what a
    # restarted engine inherits (the tank itself is charged when the master reports it).
    tank_committed_j: float
    # Line: its centre; curve: Γ(½); slave frame, [m] (floats: telemetry, sent as they are).
    fixture_origin_m: tuple[float, float, float] | None = None

    @classmethod
    def from_fields(cls, fields: dict[str, Any]) -> EngineState:
        """The same state as ``EngineState(**fields)``, for the 200 Hz path; give every field.

        The generated frozen ``__init__`` stores the 17 fields by one ``object.__setattr__``
        each (~2 µs a tick); adopting the dict as the instance's ``__dict__`` gives the same
        frozen object at a fraction of that. The tests check it against the constructor.
        """
        state = object.__new__(cls)
        object.__setattr__(state, "__dict__", fields)
        return state


@dataclass(frozen=True)
class EngineOutput:
    """A command for the master and the engine's telemetry."""

    command: FixtureCommand
    state: EngineState
