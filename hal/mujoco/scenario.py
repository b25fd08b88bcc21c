"""Typed simulation scenario: world layout, arms, phantom, trocar sensor, surgeon (SPEC §5).

A scenario is frozen pydantic data; every field states its unit and valid range, and a
malformed YAML/JSON file is refused with a `ScenarioError` naming the field. World frame:
z up, gravity −z 9.81 m/s². Poses are (position [m], roll-pitch-yaw [rad]) with
R = Rz(yaw) Ry(pitch) Rx(roll). The surgeon's part lives in `plan.py`, the phantom's
scripted motions in `phantom_motion.py`.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import Field, Strict, ValidationError, model_validator

from hal.config_io import format_validation_errors, load_yaml
from hal.models import ArmDescription, load_arm
from hal.mujoco.errors import ScenarioError
from hal.mujoco.fields import (
    Angle,
    Force20N,
    Frozen,
    Gain,
    Real,
    RoomCoordinate,
    SlabLength,
)
from hal.mujoco.phantom_motion import PhantomMotion, SineMotion, StepMotion
from hal.mujoco.plan import SurgeonSetup

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
__all__ = [  # the motion models are part of a scenario's data
    "ArmSetup",
    "PhantomMotion",
    "PhantomSetup",
    "PidGains",
    "Pose",
    "PsmSetup",
    "Scenario",
    "SensorSetup",
    "SineMotion",
    "StepMotion",
    "SurgeonSetup",
    "arm_description",
    "load_scenario",
    "parse_scenario",
    "save_scenario",
]


@cache
def arm_description(kind: Literal["mtm", "psm"]) -> ArmDescription:
    """The built-in robot description of the MTM or the PSM (hal/models), loaded once."""
    return load_arm(kind)


class Pose(Frozen):
    """A frame in its parent: position_m (3,) in [m], each in [−5, 5]; rpy_rad (3,) roll,
    pitch, yaw in [rad], each in [−π, π], R = Rz(yaw) Ry(pitch) Rx(roll)."""

    position_m: tuple[RoomCoordinate, RoomCoordinate, RoomCoordinate]
    rpy_rad: tuple[Angle, Angle, Angle] = (0.0, 0.0, 0.0)

    def rotation(self) -> np.ndarray:
        """(3, 3) rotation of the frame in its parent."""
        r, p, y = self.rpy_rad
        cr, sr = math.cos(r), math.sin(r)
        cp, sp = math.cos(p), math.sin(p)
        cy, sy = math.cos(y), math.sin(y)
        return np.array(
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous transform of the frame in its parent."""
        T = np.eye(4)
        T[:3, :3] = self.rotation()
        T[:3, 3] = self.position_m
        return T


class PidGains(Frozen):
    """Joint PID of servo_jp, one entry per joint (revolute | prismatic units):
    kp in [N m/rad | N/m], ki in [N m/(rad s) | N/(m s)], kd in [N m s/rad | N s/m];
    i_limit in [N m | N] bounds |ki ∫e| (anti-windup); all in [0, 1e6]. Efforts are clamped
    to ftmax.
    """

    kp: tuple[Gain, ...]
    ki: tuple[Gain, ...]
    kd: tuple[Gain, ...]
    i_limit: tuple[Gain, ...]


class ArmSetup(Frozen):
    """One arm: CRTK name (e.g. "MTMR", "PSM1"), base pose in the world, initial joint
    positions q0 (n,) in [rad | m] within the joint limits, and its servo_jp PID."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")]
    base: Pose
    q0: tuple[Real, ...]
    pid: PidGains


class PsmSetup(ArmSetup):
    """The PSM: its base origin is the remote centre of motion, so `base.position_m` is the
    trocar point. tool_tip_radius_m in [0.5 mm, 10 mm]: the colliding sphere at the tool
    frame (the jaws)."""

    tool_tip_radius_m: Real = Field(0.002, ge=5e-4, le=0.01)


class PhantomSetup(Frozen):
    """Silicone phantom slab on a stiff support.

    pose: the undisturbed top-surface centre in the world (slab normal = local +z).
    size_m: slab length, width, thickness in [m], each in [5 mm, 1 m].
    support_thickness_m in [5 mm, 0.5 m]: stiff block under the slab.
    stiffness_n_per_m in [10, 1e5] and damping_n_s_per_m in [0, 1e3]: normal compliance of
      the surface (a 1 N press indents 1/stiffness, 3.3 mm at the default 300 N/m).
    surface_mass_kg in [1 g, 1 kg]: moving mass of the compliant surface.
    friction in [0, 2]: tool–tissue Coulomb friction coefficient.
    contact_timeconst_s in [2 dt, 0.1]: MuJoCo solref time constant of the tool–slab contact
      (the contact itself is stiff, ~50 µm/N at 5 ms; the compliance is the surface's).
    """

    pose: Pose = Pose(position_m=(0.0, 0.0, 0.10))
    size_m: tuple[SlabLength, SlabLength, SlabLength] = (0.15, 0.15, 0.02)
    support_thickness_m: Real = Field(0.03, ge=0.005, le=0.5)
    stiffness_n_per_m: Real = Field(300.0, ge=10.0, le=1e5)
    damping_n_s_per_m: Real = Field(5.0, ge=0.0, le=1e3)
    surface_mass_kg: Real = Field(0.02, ge=1e-3, le=1.0)
    friction: Real = Field(0.3, ge=0.0, le=2.0)
    contact_timeconst_s: Real = Field(0.005, ge=1e-4, le=0.1)


class SensorSetup(Frozen):
    """Trocar force sensor: white Gaussian noise_sigma_n in [0, 5] N per axis, constant
    bias_n (3,) each in [−20, 20] N, first-order bandwidth_hz in (0, 1/(2 dt)] Hz."""

    noise_sigma_n: Real = Field(0.02, ge=0.0, le=5.0)
    bias_n: tuple[Force20N, Force20N, Force20N] = (0.05, -0.03, 0.08)
    bandwidth_hz: Real = Field(200.0, gt=0.0, le=1e4)


def _check_arm(setup: ArmSetup, desc: ArmDescription, field: str) -> list[str]:
    n, problems = desc.n_joints, []
    if len(setup.q0) != n:
        problems.append(f"{field}.q0: needs {n} values for joints {list(desc.joint_names)}")
    else:
        for k, (q, lo, hi) in enumerate(zip(setup.q0, desc.qmin, desc.qmax, strict=True)):
            if not lo <= q <= hi:
                problems.append(
                    f"{field}.q0[{k}] ({desc.joint_names[k]}) = {q} outside [{lo}, {hi}]"
                )
    for gain in ("kp", "ki", "kd", "i_limit"):
        if len(getattr(setup.pid, gain)) != n:
            problems.append(f"{field}.pid.{gain}: needs {n} values, one per joint")
    return problems


class Scenario(Frozen):
    """A whole simulated experiment.

    seed ≥ 0: seeds every random stream (sensor noise, tremor, wander phases).
    dt_s in [0.1 ms, 2 ms]: physics and control period (1 ms = 1 kHz).
    duration_s in (0, 3600]: length of the experiment.
    """

    name: Annotated[str, Field(min_length=1, max_length=64)] = "default"
    description: str = ""
    seed: Annotated[int, Strict(), Field(ge=0, le=2**63 - 1)] = 0
    dt_s: Real = Field(0.001, ge=1e-4, le=2e-3)
    duration_s: Real = Field(70.0, gt=0.0, le=3600.0)
    mtm: ArmSetup
    psm: PsmSetup
    phantom: PhantomSetup = PhantomSetup()
    phantom_motion: tuple[PhantomMotion, ...] = ()
    sensor: SensorSetup = SensorSetup()
    surgeon: SurgeonSetup

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        problems = _check_arm(self.mtm, arm_description("mtm"), "mtm")
        problems += _check_arm(self.psm, arm_description("psm"), "psm")
        if self.mtm.name == self.psm.name:
            problems.append(f"psm.name: must differ from mtm.name ({self.mtm.name!r})")
        if self.phantom.contact_timeconst_s < 2.0 * self.dt_s:
            problems.append(
                f"phantom.contact_timeconst_s ({self.phantom.contact_timeconst_s}) must be "
                f">= 2 dt_s = {2.0 * self.dt_s} for a stable contact"
            )
        if self.sensor.bandwidth_hz > 0.5 / self.dt_s:
            problems.append(
                f"sensor.bandwidth_hz ({self.sensor.bandwidth_hz}) must be <= the Nyquist "
                f"rate 1/(2 dt_s) = {0.5 / self.dt_s}"
            )
        if problems:
            raise ValueError("\n  ".join(problems))
        return self


def parse_scenario(data: Any, source: str = "<data>") -> Scenario:
    """Validate an already-parsed mapping; raises ScenarioError naming the field."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(format_validation_errors(f"invalid scenario {source}", err)) from err


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a YAML (or JSON) file, or a built-in name ("default",
    "pose_adaptation", "geometry_adaptation"); raises ScenarioError naming the field."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = SCENARIO_DIR / f"{path}.yaml"
    if not p.is_file():
        builtins = sorted(f.stem for f in SCENARIO_DIR.glob("*.yaml"))
        raise ScenarioError(f"no scenario file '{path}'; built-in scenarios: {builtins}")
    try:
        text = p.read_text(encoding="utf-8")
        data = json.loads(text) if p.suffix == ".json" else load_yaml(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, json.JSONDecodeError) as err:
        raise ScenarioError(f"cannot read scenario {p}: {err}") from err
    except RecursionError:
        raise ScenarioError(f"cannot read scenario {p}: nested too deeply") from None
    return parse_scenario(data, str(p))


class _FlowMapping(dict[str, Any]):
    """A mapping written on one line (plan waypoints, phantom motions)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _FlowMapping,
    lambda dumper, data: dumper.represent_mapping("tag:yaml.org,2002:map", data, flow_style=True),
)


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write the scenario as YAML (or JSON for a .json path); load_scenario reads it back."""
    p = Path(path)
    data = scenario.model_dump(mode="json", exclude_none=True)
    if p.suffix == ".json":
        text = json.dumps(data, indent=2, ensure_ascii=False)
    else:
        data["phantom_motion"] = [_FlowMapping(m) for m in data["phantom_motion"]]
        data["surgeon"]["plan"] = [_FlowMapping(w) for w in data["surgeon"]["plan"]]
        text = yaml.dump(
            data,
            Dumper=_Dumper,
            sort_keys=False,
            default_flow_style=None,
            width=100,
            allow_unicode=True,
        )
    p.write_text(text, encoding="utf-8")
