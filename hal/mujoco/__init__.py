"""MuJoCo simulator backend: a simulated dVRK (MTM, PSM), silicone phantom, trocar force
sensor and scripted surgeon, stepped in lockstep or in real time (SPEC §1, §5).

Entry points: `load_scenario` → `SimRunner(scenario)` (builds the `SimWorld`, surgeon,
sensor and the in-process devices `SimArm`, `SimForceSensor`, `SimFootPedals`).
"""

from hal.mujoco.clock import LockstepClock, RealTimeClock, TimingStats
from hal.mujoco.devices import SimArm, SimFootPedals, SimForceSensor
from hal.mujoco.errors import (
    CommandError,
    CommandRangeError,
    CommandShapeError,
    DeviceStateError,
    NonFiniteCommandError,
    ScenarioError,
    SimError,
    SimulationFaultError,
    UnknownJointError,
)
from hal.mujoco.gravity import GravityCompensation
from hal.mujoco.runner import Controller, SimRunner
from hal.mujoco.scenario import Scenario, load_scenario, parse_scenario, save_scenario
from hal.mujoco.sensor import TrocarSensorModel
from hal.mujoco.surgeon import ScriptedSurgeon
from hal.mujoco.truth import GroundTruth, TruthLog
from hal.mujoco.world import SimWorld

__all__ = [
    "CommandError",
    "CommandRangeError",
    "CommandShapeError",
    "Controller",
    "DeviceStateError",
    "GravityCompensation",
    "GroundTruth",
    "LockstepClock",
    "NonFiniteCommandError",
    "RealTimeClock",
    "Scenario",
    "ScenarioError",
    "ScriptedSurgeon",
    "SimArm",
    "SimError",
    "SimFootPedals",
    "SimForceSensor",
    "SimRunner",
    "SimWorld",
    "SimulationFaultError",
    "TimingStats",
    "TrocarSensorModel",
    "TruthLog",
    "UnknownJointError",
    "load_scenario",
    "parse_scenario",
    "save_scenario",
]
