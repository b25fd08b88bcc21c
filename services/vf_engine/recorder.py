"""Interaction-point recording: slave tip positions while the tool touches tissue (13)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.vec3 import norm3

Vec3 = NDArray[np.float64]


@dataclass
class InteractionRecorder:
    """Ordered interaction points with the contact-force direction at each.

    A point is kept only if it lies at least ``spacing_m`` from the previous kept one, so
    a tool resting on the tissue does not pile up duplicates that would bias a fit.

    Attributes:
        spacing_m: De-duplication distance in [m] (slave frame).
        capacity: Most points kept; the oldest are dropped first.
    """

    spacing_m: float = 5e-4
    capacity: int = 2000
    _points: deque[Vec3] = field(init=False, repr=False)
    _normals: deque[Vec3] = field(init=False, repr=False)
    total_recorded: int = field(default=0, init=False)
    _last_xyz: tuple[float, float, float] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._points = deque(maxlen=self.capacity)
        self._normals = deque(maxlen=self.capacity)

    def __len__(self) -> int:
        return len(self._points)

    def offer(self, tip_m: Vec3, contact_force_n: Vec3) -> bool:
        """Record ``tip_m`` (3,) with the force (3,) the tissue exerts on the tool.

        Returns:
            True if the point was kept.
        """
        # Floats, not numpy: this runs at every tick in contact, mostly to say no.
        x0, x1, x2 = np.asarray(tip_m, dtype=np.float64).tolist()
        if self._last_xyz is not None:
            p0, p1, p2 = self._last_xyz
            d0, d1, d2 = x0 - p0, x1 - p1, x2 - p2
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < self.spacing_m:
                return False
        self._last_xyz = (x0, x1, x2)
        f_norm = norm3(contact_force_n)
        normal = contact_force_n / f_norm if f_norm > 0.0 else np.zeros(3)
        self._points.append(np.array(tip_m, dtype=np.float64))
        self._normals.append(normal)
        self.total_recorded += 1
        return True

    @property
    def last_m(self) -> tuple[float, float, float] | None:
        """The newest kept point [m] (slave frame), or None."""
        return self._last_xyz

    def clear(self) -> None:
        """Forget every point (a new drawing starts)."""
        self._points.clear()
        self._normals.clear()
        self._last_xyz = None

    def points(self, last: int | None = None) -> NDArray[np.float64]:
        """The kept points (N, 3), oldest first; only the newest ``last`` if given."""
        pts = list(self._points)[-last:] if last else list(self._points)
        return np.array(pts, dtype=np.float64).reshape(-1, 3)

    def mean_normal(self, last: int | None = None) -> Vec3:
        """Mean contact-force direction (3,) (the outward surface normal estimate)."""
        ns = list(self._normals)[-last:] if last else list(self._normals)
        if not ns:
            return np.array([0.0, 0.0, 1.0])
        m = np.mean(ns, axis=0)
        n = norm3(m)
        return m / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
