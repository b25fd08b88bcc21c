"""Surgeon plans of the paper's experiments (SPEC §5), written as scenario files.

Tool paths are designed on the phantom (world frame) and mapped to MTM handle targets
through the default teleoperation: scale 0.2, registration R_sm from the world (see
`SimWorld.rotation_psm_base_from_mtm_base`), anchored at the initial poses (t = 0). A tool
pressed `depth` into the phantom sits `depth` below the surface plus the tip radius.

Regenerate the built-in files with `python -m hal.mujoco.plan_builder`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hal.interfaces import PedalState
from hal.models import fk_tool
from hal.mujoco.errors import ScenarioError
from hal.mujoco.plan import Waypoint
from hal.mujoco.scenario import (
    SCENARIO_DIR,
    Scenario,
    SineMotion,
    StepMotion,
    arm_description,
    load_scenario,
    save_scenario,
)

TELEOP_SCALE = 0.2  # dVRK default
POSE_LINES_X_Y = (-0.008, 0.010, -0.012, 0.012)  # line 1 at x1, line 2 at x2, y0 → y1 [m]
# (shift (x, y) [m], angle [rad], wiggle [m]) of curve 1 and curve 2 (after the shift)
GEOMETRY_CURVES = (((0.0, 0.0), 0.0, 0.005), ((0.004, 0.006), math.radians(20.0), 0.008))
PRESS_DEPTH_M = 0.004  # ≈ 1.2 N at 300 N/m: above the 0.5 N interaction threshold δ
LIFT_M = 0.008  # tool above the surface when moving between regions
# While drawing a fixture with the coag pedal held, the surgeon traces the path with care:
# a quarter of the lateral wander of the guided dissection that follows.
CAREFUL_WANDER = 0.25


class HandleMap:
    """Tool-tip points in the world ↔ MTM handle targets (MTM base frame)."""

    def __init__(self, scenario: Scenario) -> None:
        T_mtm = scenario.mtm.base.matrix()
        T_psm = scenario.psm.base.matrix()
        self.R_mtm = T_mtm[:3, :3]
        self.handle0 = fk_tool(arm_description("mtm"), np.array(scenario.mtm.q0))[:3, 3]
        tool0 = fk_tool(arm_description("psm"), np.array(scenario.psm.q0))
        self.tool0_world = T_psm[:3, :3] @ tool0[:3, 3] + T_psm[:3, 3]
        ph = scenario.phantom
        self.surface_z = ph.pose.position_m[2]
        self.tip_radius = scenario.psm.tool_tip_radius_m

    def handle(self, tool_world: np.ndarray) -> tuple[float, float, float]:
        """Handle target (MTM base) that teleoperates the tool frame to tool_world (3,)."""
        d = self.R_mtm.T @ (np.asarray(tool_world) - self.tool0_world) / TELEOP_SCALE
        x = self.handle0 + d
        return (
            round(float(x[0]), 5) + 0.0,
            round(float(x[1]), 5) + 0.0,
            round(float(x[2]), 5) + 0.0,
        )

    def on_surface(self, x: float, y: float, depth: float) -> tuple[float, float, float]:
        """Handle target for the tool at (x, y) [m] (world), `depth` [m] into the surface
        (negative: above it)."""
        return self.handle(np.array([x, y, self.surface_z + self.tip_radius - depth]))


def _stroke_times(t0: float, t1: float, n: int) -> list[float]:
    return [t0 + (t1 - t0) * k / n for k in range(1, n + 1)]


def pose_adaptation(base: Scenario) -> Scenario:
    """Fig. 4: dissections along line 1, leave at ≈20 s, free motion 20–25 s, new region
    (line 2) from 25 s, lift at 50 s. Lines along world y, 1.8 cm apart in x."""
    h = HandleMap(base)
    x1, x2, y0, y1 = POSE_LINES_X_Y
    start = h.handle(h.tool0_world)
    wp: list[Waypoint] = [
        Waypoint(t_s=0.0, position_m=start),
        Waypoint(t_s=1.0, position_m=start),
        Waypoint(t_s=3.0, position_m=h.on_surface(x1, y0, -LIFT_M)),
        Waypoint(t_s=4.0, position_m=h.on_surface(x1, y0, PRESS_DEPTH_M)),
    ]
    for k, t in enumerate(_stroke_times(4.0, 19.0, 4)):
        wp.append(
            Waypoint(t_s=t, position_m=h.on_surface(x1, y1 if k % 2 == 0 else y0, PRESS_DEPTH_M))
        )
    # Leave: lift and move towards region 2 (the fixture's vanishing radius is exceeded).
    wp.append(Waypoint(t_s=21.0, position_m=h.on_surface(0.5 * (x1 + x2), y1, -LIFT_M)))
    wp.append(Waypoint(t_s=24.0, position_m=h.on_surface(x2, y0, -LIFT_M)))
    wp.append(Waypoint(t_s=26.0, position_m=h.on_surface(x2, y0, PRESS_DEPTH_M)))
    for k, t in enumerate(_stroke_times(26.0, 50.0, 6)):
        wp.append(
            Waypoint(t_s=t, position_m=h.on_surface(x2, y1 if k % 2 == 0 else y0, PRESS_DEPTH_M))
        )
    wp.append(Waypoint(t_s=52.0, position_m=h.on_surface(x2, y0, -LIFT_M)))
    wp.append(Waypoint(t_s=56.0, position_m=start))
    surgeon = base.surgeon.model_copy(update={"plan": tuple(wp), "interpolation": "min_jerk"})
    return base.model_copy(
        update={
            "name": "pose_adaptation",
            "description": "SPEC §5 Fig. 4: pose adaptation, two separated straight dissections",
            "duration_s": 60.0,
            "phantom_motion": (),
            "surgeon": surgeon,
        }
    )


def _curve(
    s: float, shift: tuple[float, float], angle: float, wiggle: float
) -> tuple[float, float]:
    """A curvilinear path on the phantom, s in [0, 1] → (x, y) [m], world."""
    u, v = -0.014 + 0.028 * s, wiggle * math.sin(2.0 * math.pi * s)
    c, si = math.cos(angle), math.sin(angle)
    return shift[0] + c * u - si * v, shift[1] + si * u + c * v


def _trace(
    h: HandleMap,
    t0: float,
    t1: float,
    forward: bool,
    shift: tuple[float, float],
    angle: float,
    wiggle: float,
    step_s: float = 0.25,
) -> list[Waypoint]:
    n = max(1, round((t1 - t0) / step_s))
    out = []
    for k in range(1, n + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * k / n)  # rest at both ends
        x, y = _curve(s if forward else 1.0 - s, shift, angle, wiggle)
        out.append(
            Waypoint(
                t_s=round(t0 + (t1 - t0) * k / n, 6), position_m=h.on_surface(x, y, PRESS_DEPTH_M)
            )
        )
    return out


def geometry_adaptation(base: Scenario) -> Scenario:
    """Fig. 5: record curve 1 with coag held [0, 13] s, guided [13, 32] s, environment change
    (phantom shifted at 30 s), coag held [32, 51] s recording curve 2, guided [51, 70] s."""
    h = HandleMap(base)
    c1, c2 = GEOMETRY_CURVES
    shift2 = c2[0]
    start = h.handle(h.tool0_world)
    x, y = _curve(0.0, *c1)
    wp = [
        Waypoint(t_s=0.0, position_m=start, coag=PedalState.PRESSED, wander_gain=CAREFUL_WANDER),
        Waypoint(t_s=1.0, position_m=h.on_surface(x, y, PRESS_DEPTH_M)),
    ]
    wp += _trace(h, 1.0, 12.0, True, *c1)
    wp.append(
        Waypoint(t_s=13.0, position_m=wp[-1].position_m, coag=PedalState.RELEASED, wander_gain=1.0)
    )
    for k, (t0, t1) in enumerate([(13.0, 19.0), (19.0, 25.0), (25.0, 30.0)]):
        wp += _trace(h, t0, t1, k % 2 == 1, *c1)
    x, y = _curve(0.0, *c2)
    wp.append(Waypoint(t_s=31.0, position_m=h.on_surface(x, y, -LIFT_M)))
    wp.append(
        Waypoint(
            t_s=32.0,
            position_m=h.on_surface(x, y, PRESS_DEPTH_M),
            coag=PedalState.PRESSED,
            wander_gain=CAREFUL_WANDER,
        )
    )
    wp += _trace(h, 32.0, 50.0, True, *c2)
    wp.append(
        Waypoint(t_s=51.0, position_m=wp[-1].position_m, coag=PedalState.RELEASED, wander_gain=1.0)
    )
    for k, (t0, t1) in enumerate([(51.0, 57.0), (57.0, 63.0), (63.0, 69.0)]):
        wp += _trace(h, t0, t1, k % 2 == 1, *c2)
    surgeon = base.surgeon.model_copy(update={"plan": tuple(wp), "interpolation": "linear"})
    motion = StepMotion(kind="step", t_s=30.0, displacement_m=(*shift2, 0.0), ramp_s=1.0)
    return base.model_copy(
        update={
            "name": "geometry_adaptation",
            "description": "SPEC §5 Fig. 5: geometry adaptation, redraw after a phantom shift",
            "duration_s": 70.0,
            "phantom_motion": (motion,),
            "surgeon": surgeon,
        }
    )


HEADER = """# {name}: {description}.
# GENERATED by `python -m hal.mujoco.plan_builder` from default.yaml (edit the builder, not
# this file). Surgeon targets are MTM handle positions (MTM base frame) mapped from tool
# paths on the phantom through the default teleoperation (scale 0.2, anchored at t = 0).
"""


def main(directory: Path = SCENARIO_DIR) -> None:
    base = load_scenario(directory / "default.yaml")
    for scenario in (pose_adaptation(base), geometry_adaptation(base)):
        scenario = Scenario.model_validate(scenario.model_dump())  # re-validate the copy
        path = directory / f"{scenario.name}.yaml"
        save_scenario(scenario, path)
        text = path.read_text(encoding="utf-8")
        header = HEADER.format(name=scenario.name, description=scenario.description)
        path.write_text(header + text, encoding="utf-8")


if __name__ == "__main__":
    main()


# --------------------------------------------------------------- the planned (true) paths


@dataclass(frozen=True)
class TruePath:
    """A planned tool path on the phantom, in the world frame, and when it is followed.

    Attributes:
        t_start_s, t_end_s: The window in which the surgeon dissects along it, in [s].
        guided_from_s: From when a fixture on it is fully on (after fit and fade-in), [s].
        points_world_m: Dense polyline (N, 3) on the phantom surface, world frame, [m].
    """

    t_start_s: float
    t_end_s: float
    guided_from_s: float
    points_world_m: np.ndarray


def true_paths(scenario: Scenario, time_factor: float = 1.0) -> list[TruePath]:
    """The planned paths of a built-in experiment scenario (pose_ or geometry_adaptation),
    with their windows scaled by ``time_factor`` (see :func:`compress_time`)."""
    f = time_factor
    h = HandleMap(scenario)
    z = h.surface_z
    s = np.linspace(0.0, 1.0, 2001)
    if scenario.name == "pose_adaptation":
        x1, x2, y0, y1 = POSE_LINES_X_Y
        out = []
        for x, t0, t1, tg in ((x1, 4.0, 19.0, 6.0), (x2, 26.0, 50.0, 30.0)):
            pts = np.column_stack([np.full_like(s, x), y0 + (y1 - y0) * s, np.full_like(s, z)])
            out.append(TruePath(t0 * f, t1 * f, tg * f, pts))
        return out
    if scenario.name == "geometry_adaptation":
        out = []
        for (shift, angle, wiggle), t0, t1, tg in (
            (GEOMETRY_CURVES[0], 1.0, 30.0, 16.0),
            (GEOMETRY_CURVES[1], 32.0, 69.0, 54.0),
        ):
            xy = np.array([_curve(u, shift, angle, wiggle) for u in s])
            out.append(TruePath(t0 * f, t1 * f, tg * f, np.column_stack([xy, np.full_like(s, z)])))
        return out
    raise ScenarioError(
        f"no planned paths for scenario {scenario.name!r}; valid: pose_adaptation, "
        "geometry_adaptation"
    )


def compress_time(scenario: Scenario, factor: float) -> Scenario:
    """The same experiment ``factor`` (0 < factor ≤ 1) times as long: every plan time, the
    duration and the phantom motion's timing scaled; for short test runs of the experiments
    (the surgeon then moves 1/factor times faster)."""
    if not 0.0 < factor <= 1.0:
        raise ScenarioError(f"time factor {factor!r} is out of range; valid: (0, 1]")
    plan = tuple(
        w.model_copy(update={"t_s": round(w.t_s * factor, 6)}) for w in scenario.surgeon.plan
    )
    motion: list[StepMotion | SineMotion] = []
    for mo in scenario.phantom_motion:
        if isinstance(mo, StepMotion):
            motion.append(
                mo.model_copy(update={"t_s": mo.t_s * factor, "ramp_s": mo.ramp_s * factor})
            )
        else:
            motion.append(mo.model_copy(update={"frequency_hz": mo.frequency_hz / factor}))
    return scenario.model_copy(
        update={
            "duration_s": scenario.duration_s * factor,
            "surgeon": scenario.surgeon.model_copy(update={"plan": plan}),
            "phantom_motion": tuple(motion),
        }
    )
