"""The affine teleoperation map between master and slave positions (dVRK, SPEC §7).

    x_slave = x_slave_0 + scale · R_sm (x_master − x_master_0)  =  A x_master + b

with A = scale · R_sm. R_sm rotates master-base directions into slave-base directions
(the registration of the two arms through the camera). A clutch changes the anchors
(x_master_0, x_slave_0) but not A, so a fixture held in the slave frame stays on the tissue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.errors import InvalidInputError

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
_I3 = np.eye(3)
_ORTHO_TOL = 1e-6 + 1e-5 * _I3  # np.allclose's atol + rtol·|I|
_I3.flags.writeable = _ORTHO_TOL.flags.writeable = False


class MapFloats(NamedTuple):
    """A :class:`TeleopMap` as plain floats, for the engine's 200 Hz float path.

    Attributes:
        rotation: R_sm row-major (9,).
        master_anchor_m: x_master_0 (3,), master base frame, in [m].
        slave_anchor_m: x_slave_0 (3,), slave base frame, in [m].
        scale: The motion scale.
    """

    rotation: tuple[float, ...]
    master_anchor_m: tuple[float, ...]
    slave_anchor_m: tuple[float, ...]
    scale: float


@dataclass(frozen=True)
class TeleopMap:
    """Master ↔ slave position map; immutable (its arrays are read-only copies).

    Attributes:
        scale: Motion scale (dVRK default 0.2), > 0.
        rotation_slave_from_master: R_sm (3, 3).
        master_anchor_m: x_master_0 (3,), master base frame, in [m].
        slave_anchor_m: x_slave_0 (3,), slave base frame, in [m].
    """

    scale: float = 0.2
    rotation_slave_from_master: Mat3 = field(default_factory=lambda: np.eye(3))
    master_anchor_m: Vec3 = field(default_factory=lambda: np.zeros(3))
    slave_anchor_m: Vec3 = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0.0):
            raise InvalidInputError(f"scale = {self.scale!r} is out of range; valid: (0, inf)")
        R = np.asarray(self.rotation_slave_from_master, dtype=np.float64)
        # np.allclose(RᵀR, I, atol=1e-6) (rtol 1e-5) exactly, minus its overhead: this map
        # is rebuilt from every slave state the engine receives (200 Hz).
        if R.shape != (3, 3) or not bool((np.abs(R.T @ R - _I3) <= _ORTHO_TOL).all()):
            raise InvalidInputError("rotation_slave_from_master must be a (3, 3) rotation matrix")
        (a, b, c), (d, e, f), (g, h, i) = R.tolist()
        if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0.0:
            # Orthogonal but a mirror: the slave would move left when the master moves right.
            raise InvalidInputError(
                "rotation_slave_from_master must be a rotation (det +1); got a reflection"
            )
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "rotation_slave_from_master", _frozen_copy(R))
        for name in ("master_anchor_m", "slave_anchor_m"):
            anchor = np.asarray(getattr(self, name), dtype=np.float64)
            if anchor.shape != (3,) or not math.isfinite(float(anchor.sum())):
                raise InvalidInputError(f"{name} must be a finite (3,) position [m]")
            # Copies, read-only: floats() is taken once, and the map must not change
            # under a fixture rendered through it.
            object.__setattr__(self, name, _frozen_copy(anchor))

    @cached_property
    def floats(self) -> MapFloats:
        """The map as plain floats (taken once per map)."""
        return MapFloats(
            tuple(self.rotation_slave_from_master.ravel().tolist()),
            tuple(self.master_anchor_m.tolist()),
            tuple(self.slave_anchor_m.tolist()),
            self.scale,
        )

    def to_slave(self, x_master_m: Vec3) -> Vec3:
        """Slave-frame position (3,) of a master-frame position (3,), in [m]."""
        R = self.rotation_slave_from_master
        return self.slave_anchor_m + self.scale * (R @ (x_master_m - self.master_anchor_m))

    def to_master(self, x_slave_m: Vec3) -> Vec3:
        """Master-frame position (3,) of a slave-frame position (3,), in [m]."""
        R = self.rotation_slave_from_master
        return self.master_anchor_m + (R.T @ (x_slave_m - self.slave_anchor_m)) / self.scale

    def direction_to_master(self, d_slave: Vec3) -> Vec3:
        """Master-frame direction (3,) of a slave-frame direction (3,); lengths kept."""
        return self.rotation_slave_from_master.T @ d_slave


def _frozen_copy(a: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out
