"""Ground truth of a simulated run: what really happened at each tick, for validation.

`GroundTruth` is one frozen snapshot; `TruthLog` records the same quantities into
preallocated arrays at every tick (cheap enough to leave on for a whole experiment).
Frames: hand force and handle quantities in the MTM base frame; contact force and PSM tool
in the PSM base frame; phantom in the world. Forces are those that acted over the tick that
ended at t_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hal.mujoco.sensor import TrocarSensorModel
from hal.mujoco.surgeon import ScriptedSurgeon
from hal.mujoco.world import SimWorld

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class GroundTruth:
    """One tick's truth.

    Attributes:
        tick, t_s: tick count and simulated time [s].
        hand_force_n: (3,) true hand force on the handle [N], MTM base frame.
        handle_target_m: (3,) the surgeon's planned handle target [m], MTM base frame, that
            the hand pulled toward over the tick (the plan at t_s − dt).
        contact_force_n: (3,) true tissue force on the tool [N], PSM base frame.
        sensor_force_n: (3,) what the trocar sensor reported [N], PSM base frame.
        phantom_pose: (4, 4) phantom frame (undisturbed top-surface centre) in the world.
        surface_displacement_m: compliant surface along the slab normal [m] (< 0 pressed).
        mtm_tool_pose: (4, 4) MTM tool frame (DH 7) in the MTM base frame.
        psm_tool_pose: (4, 4) PSM tool frame in the PSM base frame.
        mtm_q, psm_q: (7,), (6,) joint positions [rad | m].
    """

    tick: int
    t_s: float
    hand_force_n: Vec
    handle_target_m: Vec
    contact_force_n: Vec
    sensor_force_n: Vec
    phantom_pose: Vec
    surface_displacement_m: float
    mtm_tool_pose: Vec
    psm_tool_pose: Vec
    mtm_q: Vec
    psm_q: Vec


def snapshot(world: SimWorld, surgeon: ScriptedSurgeon, sensor: TrocarSensorModel) -> GroundTruth:
    """The present truth (arrays copied)."""
    return GroundTruth(
        tick=world.tick,
        t_s=world.time_s,
        hand_force_n=world.hand_force_n.copy(),
        handle_target_m=surgeon.target_m.copy(),
        contact_force_n=world.contact_force_n.copy(),
        sensor_force_n=sensor.reading_n.copy(),
        phantom_pose=world.phantom_pose(),
        surface_displacement_m=world.surface_displacement_m(),
        mtm_tool_pose=world.mtm.tool_pose_in_base(),
        psm_tool_pose=world.psm.tool_pose_in_base(),
        mtm_q=world.mtm.qpos.copy(),
        psm_q=world.psm.qpos.copy(),
    )


class TruthLog:
    """Per-tick truth streams in preallocated arrays (rows 0 .. count−1 are valid)."""

    FIELDS = (
        "t_s",
        "hand_force_n",
        "handle_target_m",
        "contact_force_n",
        "sensor_force_n",
        "phantom_position_m",
        "surface_displacement_m",
        "mtm_tool_position_m",
        "psm_tool_position_m",
        "mtm_q",
        "psm_q",
    )

    def __init__(self, capacity: int, n_mtm: int = 7, n_psm: int = 6) -> None:
        shapes = {"t_s": (), "surface_displacement_m": (), "mtm_q": (n_mtm,), "psm_q": (n_psm,)}
        self._arrays = {f: np.zeros((capacity, *shapes.get(f, (3,)))) for f in self.FIELDS}
        self.capacity = capacity
        self.count = 0

    def record(self, world: SimWorld, surgeon: ScriptedSurgeon, sensor: TrocarSensorModel) -> None:
        """Append the present truth; raises IndexError when full."""
        k = self.count
        if k == self.capacity:
            raise IndexError(f"TruthLog full ({self.capacity} ticks); make it larger")
        a = self._arrays
        a["t_s"][k] = world.time_s
        a["hand_force_n"][k] = world.hand_force_n
        a["handle_target_m"][k] = surgeon.target_m
        a["contact_force_n"][k] = world.contact_force_n
        a["sensor_force_n"][k] = sensor.reading_n
        a["phantom_position_m"][k] = world.phantom_position_m
        a["surface_displacement_m"][k] = world.surface_displacement_m()
        a["mtm_tool_position_m"][k] = world.mtm.tool_position_in_base()
        a["psm_tool_position_m"][k] = world.psm.tool_position_in_base()
        a["mtm_q"][k] = world.mtm.qpos
        a["psm_q"][k] = world.psm.qpos
        self.count = k + 1

    def __getitem__(self, field: str) -> Vec:
        """The recorded rows of one stream (a view)."""
        return self._arrays[field][: self.count]

    def arrays(self) -> dict[str, Vec]:
        """All recorded streams, copied."""
        return {f: self[f].copy() for f in self.FIELDS}
