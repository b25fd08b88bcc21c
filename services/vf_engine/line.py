"""Straight-line fixture geometry and its least-squares pose fit (SPEC §3.4).

The line is a segment along the fixture frame's y axis (the frame's columns n, s, a are
x, y, z): points O + u·s for u in [−L/2, L/2]. The frame's z axis is the surface normal
(a free axis in the pose-adaptation task); x = y × z is the one constrained lateral axis.
"""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.vf_engine.errors import DegenerateGeometryError, NotEnoughPointsError
from services.vf_engine.nearest import NearestPoint
from services.vf_engine.so3 import F9, tuple_f9
from services.vf_engine.validate import as_finite_array
from services.vf_engine.vec3 import cross3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]

MIN_POINTS_FOR_LINE = 3


class LineFixture:
    """A straight segment of length ``length_m`` through ``origin_m`` along ``R[:, 1]``.

    Immutable. The pose is held as floats (``origin_xyz``, ``rotation_xyz``), which the
    200 Hz path reads (nearest point, Γ', pose tracking): on (3,) operands each numpy call
    costs more than its arithmetic. The arrays are built from the floats when first read,
    as a pose-tracked line is replaced at every tick and its arrays are seldom looked at.

    Attributes:
        origin_m: Segment centre O_vf (3,) in the slave (patient) frame, in [m]; read-only.
        R: Fixture frame rotation (3, 3) in the slave frame; column 1 is the line direction;
            read-only.
        length_m: Segment length L in [m].
        origin_xyz: ``origin_m`` as three floats.
        rotation_xyz: ``R`` as nine floats, row-major.
    """

    __slots__ = ("_R", "_origin_m", "length_m", "origin_xyz", "rotation_xyz")
    length_m: float
    origin_xyz: tuple[float, float, float]
    rotation_xyz: F9
    _origin_m: Vec3 | None  # built on first read
    _R: Mat3 | None

    def __init__(self, origin_m: ArrayLike, R: ArrayLike, length_m: float) -> None:
        o0, o1, o2 = np.asarray(origin_m, dtype=np.float64).reshape(3).tolist()
        self._init((o0, o1, o2), tuple_f9(np.asarray(R).reshape(3, 3)), length_m)

    @classmethod
    def from_xyz(
        cls, origin: tuple[float, float, float], rotation: F9, length_m: float
    ) -> LineFixture:
        """The line at a pose given as floats: ``origin`` (3,) in [m], ``rotation`` R
        row-major (9,) (the pose-tracking path: no array is made)."""
        line = object.__new__(cls)
        line._init(origin, rotation, length_m)
        return line

    def _init(self, origin: tuple[float, float, float], rotation: F9, length_m: float) -> None:
        object.__setattr__(self, "origin_xyz", origin)
        object.__setattr__(self, "rotation_xyz", rotation)
        object.__setattr__(self, "length_m", length_m)
        object.__setattr__(self, "_origin_m", None)
        object.__setattr__(self, "_R", None)

    def __setattr__(self, name: str, value: object) -> None:
        raise FrozenInstanceError(f"cannot assign to field {name!r}: LineFixture is immutable")

    def __reduce__(self) -> tuple[type[LineFixture], tuple[Vec3, Mat3, float]]:
        return LineFixture, (self.origin_m, self.R, self.length_m)

    def __repr__(self) -> str:
        return f"LineFixture(origin_m={self.origin_m!r}, R={self.R!r}, length_m={self.length_m!r})"

    @property
    def origin_m(self) -> Vec3:
        o = self._origin_m
        if o is None:
            o = _read_only(np.array(self.origin_xyz))
            object.__setattr__(self, "_origin_m", o)
        return o

    @property
    def R(self) -> Mat3:
        R = self._R
        if R is None:
            R = _read_only(np.array(self.rotation_xyz).reshape(3, 3))
            object.__setattr__(self, "_R", R)
        return R

    @property
    def direction(self) -> Vec3:
        """Unit line direction s = R[:, 1] (3,)."""
        return self.R[:, 1]

    def nearest(self, x_m: ArrayLike, s0: float | NearestPoint | None = None) -> NearestPoint:
        """Closest point of the segment to ``x_m`` (3,); ``s`` in [0, 1] runs along +y.

        ``s0`` is accepted for interface parity with curves; the answer is closed-form.
        """
        x0, x1, x2 = np.asarray(x_m, dtype=np.float64).reshape(3).tolist()
        s, (p0, p1, p2), _ = self.closest_xyz((x0, x1, x2))
        e0, e1, e2 = x0 - p0, x1 - p1, x2 - p2
        return NearestPoint(
            s=s, point=np.array((p0, p1, p2)), distance_m=math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        )

    def closest_xyz(
        self, x: tuple[float, float, float], s0: NearestPoint | None = None
    ) -> tuple[float, tuple[float, float, float], None]:
        """:meth:`nearest` on floats: (s, Γ(s) in [m], None: a line needs no warm start)."""
        x0, x1, x2 = x
        o0, o1, o2 = self.origin_xyz
        _, d0, _, _, d1, _, _, d2, _ = self.rotation_xyz  # column 1: the direction
        half = 0.5 * self.length_m
        u = d0 * (x0 - o0) + d1 * (x1 - o1) + d2 * (x2 - o2)
        u = min(max(u, -half), half)  # a NaN stays NaN, as with np.clip
        return (u + half) / self.length_m, (o0 + u * d0, o1 + u * d1, o2 + u * d2), None

    def position(self, s: ArrayLike) -> Vec3:
        """Γ(s) (3,) for a scalar ``s`` in [0, 1] (clamped), in [m]."""
        u = min(max(s if type(s) is float else float(np.asarray(s)), 0.0), 1.0)
        f = (u - 0.5) * self.length_m
        o0, o1, o2 = self.origin_xyz
        _, d0, _, _, d1, _, _, d2, _ = self.rotation_xyz
        return np.array((o0 + f * d0, o1 + f * d1, o2 + f * d2))

    def d1(self, s: ArrayLike) -> Vec3:
        """dΓ/ds (3,) at ``s``, in [m]: the direction times the length, constant on a line."""
        return np.array(self.d1_xyz(0.0))

    def d1_xyz(self, s: float) -> tuple[float, float, float]:
        """:meth:`d1` as three floats."""
        length = self.length_m
        _, d0, _, _, d1, _, _, d2, _ = self.rotation_xyz
        return length * d0, length * d1, length * d2


def _read_only(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)  # the floats the line holds must stay what the arrays show
    return a


def fit_line_pose(
    points_m: ArrayLike,
    normal_hint: ArrayLike,
    previous_direction: ArrayLike | None = None,
    previous_normal: ArrayLike | None = None,
) -> tuple[Vec3, Mat3]:
    """Total-least-squares pose of a line fixture from interaction points.

    Args:
        points_m: Interaction points (N, 3) in the slave frame, in [m]; N ≥ 3.
        normal_hint: Estimated surface normal (3,) (e.g. the mean contact-force
            direction); it is orthogonalised against the line and becomes the frame's z.
        previous_direction: Line direction (3,) of the previous fit; the new direction's
            sign is chosen to agree with it so the frame never flips.
        previous_normal: Frame z (3,) of the line now rendered; the new normal's sign is
            chosen to agree with it. The fixture's projector does not depend on these
            signs, but the pose tracking does: a target frame turned by π about the line
            (a predefined line whose z points into the tissue) has no rotation error
            direction, and the line would never turn to its fit.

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
    if previous_normal is not None:
        prev_n = as_finite_array(previous_normal, "previous_normal", (3,))
        if normal @ prev_n < 0.0:
            normal = -normal
    lateral = cross3(direction, normal)
    return centroid, np.column_stack([lateral, direction, normal])
