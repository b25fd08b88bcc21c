"""A guidance fixture as the engine uses it: geometry, constrained axes and identity.

The geometry (a :class:`LineFixture` or a fitted :class:`Curve`) lives in the slave
(patient) frame. The constrained axes at a point are the lateral direction b = t × n,
with t the tangent and n the surface normal; with ``free_normal`` off, both directions
orthogonal to t are constrained.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.nearest import NearestPoint

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
F3 = tuple[float, float, float]


class FixtureKind(StrEnum):
    """The kinds of guidance geometry."""

    LINE = "line"
    CURVE = "curve"


class Geometry(Protocol):
    """What a fixture geometry offers: the nearest point and the derivative dΓ/ds.

    The ``*_xyz`` variants take and give plain floats: the engine's 200 Hz path.
    ``closest_xyz`` gives (s, Γ(s), the answer to pass back as ``s0`` next time, if the
    geometry uses a warm start).
    """

    def nearest(
        self, x_m: NDArray[np.float64], s0: float | NearestPoint | None = None
    ) -> NearestPoint: ...

    def closest_xyz(
        self, x: F3, s0: NearestPoint | None = None
    ) -> tuple[float, F3, NearestPoint | None]: ...

    def position(self, s: float) -> Vec3: ...

    def d1(self, s: float) -> Vec3: ...

    def d1_xyz(self, s: float) -> F3: ...


@dataclass(frozen=True)
class Fixture:
    """A fixture in the slave frame.

    Attributes:
        kind: Line or curve.
        geometry: The curve or line, slave frame, in [m].
        normal: Surface normal estimate (3,), unit, slave frame.
        free_normal: Leave the normal direction free (the operator can press or lift).
        version: Increases with each new fit, for telemetry.
    """

    kind: FixtureKind
    geometry: Geometry
    normal: Vec3
    free_normal: bool = True
    version: int = 0

    def constrained_projector(self, s: float) -> Mat3:
        """Projector P (3, 3) onto the constrained axes at curve parameter ``s``, slave frame."""
        (a0, a1, a2), complement = self.constrained_axis(s)
        P = np.array(
            (a0 * a0, a0 * a1, a0 * a2, a1 * a0, a1 * a1, a1 * a2, a2 * a0, a2 * a1, a2 * a2)
        )
        return np.eye(3) - P.reshape(3, 3) if complement else P.reshape(3, 3)

    def constrained_axis(self, s: float) -> tuple[F3, bool]:
        """The projector at ``s`` as a unit axis a (slave frame) and its kind.

        Returns:
            (a, complement): P = a aᵀ (a = b, the lateral axis) if not ``complement``,
            else P = I − a aᵀ (a = t, both axes orthogonal to the tangent constrained).
        """
        t0, t1, t2 = self.geometry.d1_xyz(s)
        n = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2) or math.nan  # 0/0 gives NaN, as numpy does
        t0, t1, t2 = t0 / n, t1 / n, t2 / n
        if not self.free_normal:
            return (t0, t1, t2), True
        n0, n1, n2 = self.normal.tolist()
        b0, b1, b2 = t1 * n2 - t2 * n1, t2 * n0 - t0 * n2, t0 * n1 - t1 * n0  # t × n
        nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        if nb < 1e-6:
            # Tangent along the normal: no lateral axis is defined, so constrain both.
            return (t0, t1, t2), True
        return (b0 / nb, b1 / nb, b2 / nb), False
