"""A guidance fixture as the engine uses it: geometry, constrained axes and identity.

The geometry (a :class:`LineFixture` or a fitted :class:`Curve`) lives in the slave
(patient) frame. The constrained axes at a point are the lateral direction b = t × n,
with t the tangent and n the surface normal; with ``free_normal`` off, both directions
orthogonal to t are constrained.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.nearest import NearestPoint
from services.vf_engine.vec3 import cross3, norm3

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]


class FixtureKind(StrEnum):
    """The kinds of guidance geometry."""

    LINE = "line"
    CURVE = "curve"


class Geometry(Protocol):
    """What a fixture geometry offers: the nearest point and the derivative dΓ/ds."""

    def nearest(
        self, x_m: NDArray[np.float64], s0: float | NearestPoint | None = None
    ) -> NearestPoint: ...

    def position(self, s: float) -> Vec3: ...

    def d1(self, s: float) -> Vec3: ...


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
        t = np.asarray(self.geometry.d1(s), dtype=np.float64).reshape(3)
        t = t / norm3(t)
        if not self.free_normal:
            return np.eye(3) - t[:, None] * t[None, :]
        b = cross3(t, self.normal)
        nb = norm3(b)
        if nb < 1e-6:
            # Tangent along the normal: no lateral axis is defined, so constrain both.
            return np.eye(3) - t[:, None] * t[None, :]
        b = b / nb
        return b[:, None] * b[None, :]
