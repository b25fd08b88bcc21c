"""What each experiment is: its scenario, its mode, and the variants run for comparison."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from hal.interfaces import PedalState
from hal.mujoco.plan_builder import TruePath, compress_time, true_paths
from hal.mujoco.scenario import Scenario, load_scenario
from pvf.system import SystemConfig
from services.vf_engine.config import EngineConfig
from services.vf_engine.io_types import Mode
from services.vf_engine.node import EngineNodeConfig
from services.vf_engine.so3 import exp_so3
from services.vf_engine.tank import TankLaw


class Variant(StrEnum):
    """One run of an experiment."""

    OURS = "ours"  # the product: port-based tank, fixture on
    PAPER = "paper"  # the paper's tank law (26), (31), fixture on
    NO_TANK = "no_tank"  # no passivity check, fixture on
    NO_FIXTURE = "no_fixture"  # same surgeon and seed, fixture off


ALL_VARIANTS = (Variant.OURS, Variant.PAPER, Variant.NO_TANK, Variant.NO_FIXTURE)
_LAW = {Variant.OURS: TankLaw.PORT, Variant.PAPER: TankLaw.PAPER, Variant.NO_TANK: TankLaw.NONE}


@dataclass(frozen=True)
class ExperimentSpec:
    """An experiment of SPEC §5.

    Attributes:
        name: CLI name (``pose-adaptation``, ``geometry-adaptation``).
        scenario: Built-in scenario it runs.
        mode: VF engine mode.
        switch_window_s: Where to look for the master force peak at task switching, [s].
        seed: The scenario's random streams (tremor, wander, sensor noise); None: the
            scenario file's.
        drawing_wander_gain: The surgeon's lateral wander while drawing a fixture (coag
            held), relative to its dissecting wander; None: the scenario file's (the
            geometry task's is 0.25, a careful drawing, on which its path-error cut
            depends: 1.0 draws as it dissects).
    """

    name: str
    scenario: str
    mode: Mode
    switch_window_s: tuple[float, float]
    time_factor: float = 1.0  # < 1: a compressed copy for tests (see compress_time)
    seed: int | None = None
    drawing_wander_gain: float | None = None

    def with_drawing_wander(self, gain: float | None) -> ExperimentSpec:
        """The same experiment with the surgeon drawing at ``gain`` of its wander (see
        ``drawing_wander_gain``; None: the scenario file's)."""
        return replace(self, drawing_wander_gain=gain)

    def with_seed(self, seed: int | None) -> ExperimentSpec:
        """The same experiment with the surgeon's and the sensor's randomness from ``seed``
        (None: the scenario file's)."""
        return replace(self, seed=seed)

    def compressed(self, factor: float) -> ExperimentSpec:
        """The same experiment ``factor`` times as long (fades and windows scaled too)."""
        w = self.switch_window_s
        return replace(self, time_factor=factor, switch_window_s=(w[0] * factor, w[1] * factor))

    def load(self) -> Scenario:
        """The scenario."""
        sc = load_scenario(self.scenario)
        if self.seed is not None:
            # Validated: a seed out of range names the field, as a scenario file's would.
            sc = type(sc).model_validate({**sc.model_dump(), "seed": self.seed})
        if self.drawing_wander_gain is not None:
            sc = with_drawing_wander(sc, self.drawing_wander_gain)
        return sc if self.time_factor == 1.0 else compress_time(sc, self.time_factor)

    def paths(self, scenario: Scenario) -> list[TruePath]:
        """The planned dissection paths (world frame)."""
        return true_paths(scenario, self.time_factor)

    def system_config(self, scenario: Scenario, variant: Variant) -> SystemConfig:
        """Every service's configuration for ``variant``."""
        law = _LAW.get(variant, TankLaw.PORT)
        mode = Mode.OFF if variant is Variant.NO_FIXTURE else self.mode
        fade = 2.5 * self.time_factor
        core = EngineConfig(tank_law=law, fade_in_s=fade, fade_out_s=fade)
        engine = EngineNodeConfig(engine=core, initial_mode=mode)
        if self.mode is Mode.POSE:
            origin, R = initial_line_in_psm_base(scenario, self.paths(scenario)[0])
            engine = engine.model_copy(
                update={
                    "initial_line_origin_m": tuple(float(v) for v in origin),
                    "initial_line_rotation": tuple(float(v) for v in R.reshape(9)),
                }
            )
        return SystemConfig(engine=engine)


def with_drawing_wander(scenario: Scenario, gain: float) -> Scenario:
    """``scenario`` with the wander gain of every waypoint that starts a drawing (coag
    pressed, a gain set) replaced by ``gain`` in [0, 5] (validated, as a file's)."""
    data = scenario.model_dump()
    for w in data["surgeon"]["plan"]:
        if w.get("coag") == PedalState.PRESSED and w.get("wander_gain") is not None:
            w["wander_gain"] = gain
    return type(scenario).model_validate(data)


def drawing_wander_gains(scenario: Scenario) -> list[float]:
    """The wander gains the surgeon draws fixtures with, in plan order."""
    return [
        w.wander_gain
        for w in scenario.surgeon.plan
        if w.coag is PedalState.PRESSED and w.wander_gain is not None
    ]


def world_to_psm_base(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) with p_base = R (p_world − t)."""
    T = scenario.psm.base.matrix()
    return T[:3, :3].T, T[:3, 3]


def initial_line_in_psm_base(
    scenario: Scenario,
    path: TruePath,
    offset_m: float = 0.0015,
    angle_rad: float = math.radians(6.0),
) -> tuple[np.ndarray, np.ndarray]:
    """The predefined line of pose mode: "roughly on line 1" — the planned line 1 moved
    ``offset_m`` sideways and turned ``angle_rad`` about the surface normal, PSM base frame."""
    R_bw, t = world_to_psm_base(scenario)
    pts = path.points_world_m
    centre = pts.mean(axis=0) + np.array([offset_m, 0.0, 0.0])
    direction = pts[-1] - pts[0]
    direction /= np.linalg.norm(direction)
    normal = np.array([0.0, 0.0, 1.0])
    direction = exp_so3(normal * angle_rad) @ direction
    lateral = np.cross(direction, normal)
    R_world = np.column_stack([lateral, direction, normal])
    return R_bw @ (centre - t), R_bw @ R_world


EXPERIMENTS: dict[str, ExperimentSpec] = {
    "pose-adaptation": ExperimentSpec(
        "pose-adaptation", "pose_adaptation", Mode.POSE, (18.0, 24.0)
    ),
    "geometry-adaptation": ExperimentSpec(
        "geometry-adaptation", "geometry_adaptation", Mode.GEOMETRY, (30.0, 36.0)
    ),
}
