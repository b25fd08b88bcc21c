"""Pose mode's line: stepped towards its newest fit, and engaged once it sits on it.

The tracked line moves towards the fit by the pose law (SPEC §3.4, :func:`track_pose_xyz`)
a step at a time (a shorter step when the tank cannot pay for a whole one); the lock
(:mod:`pose_lock`) says when it may be rendered. Floats, not arrays: this runs at every
pose-mode tick, on the engine's 200 Hz float path (see candidate.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.config import EngineConfig
from services.vf_engine.fixture import Fixture
from services.vf_engine.line import LineFixture
from services.vf_engine.pose_lock import PoseLock, lateral_gap_m, point_on_line_near
from services.vf_engine.so3 import F3, F9, track_pose_xyz, tuple_f3, tuple_f9

PoseTarget = tuple[NDArray[np.float64], NDArray[np.float64]]  # origin (3,), R (3, 3)


class PoseTracking:
    """The pose target's floats (one conversion per fit) and the lock's last look."""

    def __init__(self, config: EngineConfig) -> None:
        self.config = config
        # The target (origin, R) as floats, keyed on the target tuple (a new one per fit).
        self._target_xyz: tuple[object, F3, F9] | None = None
        self._lock_checked: object = None  # the target the lock last looked at

    def target_floats(self, target: PoseTarget | None) -> tuple[F3, F9] | None:
        """``target`` as (origin (3,), R row-major (9,)) tuples of floats (the pose
        kernels' one type), converted once per fit."""
        if target is None:
            return None
        cached = self._target_xyz
        if cached is None or cached[0] is not target:
            cached = (target, tuple_f3(target[0]), tuple_f9(target[1]))
            self._target_xyz = cached
        return cached[1], cached[2]

    def stepped(self, fx: Fixture, target: PoseTarget | None, dt_s: float) -> Fixture:
        """``fx`` moved one pose-law step of ``dt_s`` [s] towards ``target`` (slave frame);
        ``fx`` itself if it is no line or there is no target."""
        line = fx.geometry
        floats = self.target_floats(target)
        if floats is None or not isinstance(line, LineFixture):
            return fx
        c = self.config
        t_origin, t_r = floats
        origin, r = track_pose_xyz(
            line.origin_xyz,
            line.rotation_xyz,
            t_origin,
            t_r,
            c.pose_gain_position_per_s,
            c.pose_gain_orientation_per_s,
            dt_s,
        )
        moved = LineFixture.from_xyz(origin, r, line.length_m)
        normal = np.array((r[2], r[5], r[8]))  # R[:, 2], without building R
        return Fixture(fx.kind, moved, normal, fx.free_normal, fx.version)

    def engaged(
        self,
        lock: PoseLock,
        target: PoseTarget | None,
        rendered: Fixture,
        tip_m: NDArray[np.float64],
        span_m: float,
        retrace_m: float,
    ) -> bool:
        """Whether the line may be rendered now (see :mod:`pose_lock`): the gap is taken at
        the tool tip ``tip_m`` (3,), between the tracked line ``rendered`` and ``target``,
        slave frame; ``span_m``, ``retrace_m``: of the fit's points, in [m].

        An engaged line only closes in on its fit between two fits, so once engaged the
        gap is checked when a new fit arrives rather than at every tick.
        """
        if lock.locked and self._lock_checked is target:
            return True
        self._lock_checked = target
        floats = self.target_floats(target)
        line = rendered.geometry
        if floats is None or not isinstance(line, LineFixture):
            return lock.locked
        q = point_on_line_near(tip_m.tolist(), line.origin_xyz, line.rotation_xyz)
        gap = lateral_gap_m(q, floats[0], floats[1], rendered.free_normal)
        return lock.update(gap, span_m, retrace_m)
