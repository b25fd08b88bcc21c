"""Straight-line fixture geometry and its least-squares pose fit (SPEC §3.4).

The line is a segment along the fixture frame's y axis (the frame's columns n, s, a are
x, y, z): points O + u·s for u in [−L/2, L/2]. The frame's z axis is the surface normal
(a free axis in the pose-adaptation task); x = y × z is the one constrained lateral axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import DegenerateGeometryError, NotEnoughPointsError
from services.vf_engine.nearest import NearestPoint
from services.vf_engine.validate import as_finite_array
from services.vf_engine.vec3 import cross3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

MIN_POINTS_FOR_LINE = 3


@dataclass(frozen=True)
class LineFixture:
    """A straight segment of length ``length_m`` through ``origin_m`` along ``R[:, 1]``.

    Attributes:
        origin_m: Segment centre O_vf (3,) in the slave (patient) frame, in [m].
        R: Fixture frame rotation (3, 3) in the slave frame; column 1 is the line direction.
        length_m: Segment length L in [m].
    """

    origin_m: Vec3
    R: Mat3
    length_m: float

    @property
    def direction(self) -> Vec3:
        """Unit line direction s = R[:, 1] (3,)."""
        return self.R[:, 1]

    def nearest(self, x_m: ArrayLike, s0: float | NearestPoint | None = None) -> NearestPoint:
        """Closest point of the segment to ``x_m`` (3,); ``s`` in [0, 1] runs along +y.

        ``s0`` is accepted for interface parity with curves; the answer is closed-form.
        """
        x = np.asarray(x_m, dtype=np.float64)
        half = 0.5 * self.length_m
        u = float(np.clip(self.direction @ (x - self.origin_m), -half, half))
        point = self.origin_m + u * self.direction
        return NearestPoint(
            s=(u + half) / self.length_m, point=point, distance_m=float(np.linalg.norm(x - point))
        )

    def position(self, s: ArrayLike) -> Vec3:
        """Γ(s) (3,) for a scalar ``s`` in [0, 1] (clamped), in [m]."""
        u = min(max(float(np.asarray(s)), 0.0), 1.0)
        return self.origin_m + (u - 0.5) * self.length_m * self.direction

    def d1(self, s: ArrayLike) -> Vec3:
        """dΓ/ds (3,) at ``s``, in [m]: the direction times the length, constant on a line."""
        return self.length_m * self.direction


def fit_line_pose(
    points_m: ArrayLike,
    normal_hint: ArrayLike,
    previous_direction: ArrayLike | None = None,
) -> tuple[Vec3, Mat3]:
    """Total-least-squares pose of a line fixture from interaction points.

    Args:
        points_m: Interaction points (N, 3) in the slave frame, in [m]; N ≥ 3.
        normal_hint: Estimated surface normal (3,) (e.g. the mean contact-force
            direction); it is orthogonalised against the line and becomes the frame's z.
        previous_direction: Line direction (3,) of the previous fit; the new direction's
            sign is chosen to agree with it so the frame never flips.

    Returns:
        (origin (3,) = centroid, R (3, 3) with columns x = y × z, y = direction, z = normal).

    Raises:
        NotEnoughPointsError: Fewer than 3 points.
        DegenerateGeometryError: The points have no principal direction (all coincident) or
            the normal hint is parallel to the line.
    """
    pts = as_finite_array(points_m, "points_m", (None, 3))
    if pts.shape[0] < MIN_POINTS_FOR_LINE:
        raise NotEnoughPointsError(
            f"a line pose needs at least {MIN_POINTS_FOR_LINE} points, got {pts.shape[0]}"
        )
    centroid = pts.mean(axis=0)
    _, sing, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    if sing[0] < 1e-9:
        raise DegenerateGeometryError("all interaction points coincide: no line direction")
    direction = vt[0]
    if previous_direction is not None:
        prev = as_finite_array(previous_direction, "previous_direction", (3,))
        if direction @ prev < 0.0:
            direction = -direction
    normal = as_finite_array(normal_hint, "normal_hint", (3,))
    normal = normal - (normal @ direction) * direction
    n_norm = float(np.linalg.norm(normal))
    if n_norm < 1e-6:
        raise DegenerateGeometryError("normal_hint is parallel to the fitted line direction")
    normal = normal / n_norm
    lateral = cross3(direction, normal)
    return centroid, np.column_stack([lateral, direction, normal])
