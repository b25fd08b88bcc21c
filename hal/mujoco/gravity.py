"""Gravity-compensation helper for tests and tools: g(q) of an arm of a `SimWorld`, from
pinocchio on the same description, with gravity expressed in the arm's (mounted) base frame.

The simulator itself never compensates gravity: on the MTM that is the master service's job.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hal.models import build_model
from hal.mujoco.world import SimWorld

Vec = NDArray[np.float64]


class GravityCompensation:
    """τ_g(q) (n,) in [N m | N] for one arm of `world` (by its CRTK name)."""

    def __init__(self, world: SimWorld, arm_name: str) -> None:
        self.arm = world.arms[arm_name]
        g = world.gravity_in_base(arm_name)
        self.model = build_model(self.arm.desc, gravity_in_base=(g[0], g[1], g[2]))
        self._data = self.model.createData()

    def torque(self, q: Vec | None = None) -> Vec:
        """Gravity torque at q (n,), default the arm's present position (a new array)."""
        q = self.arm.qpos if q is None else q
        out: Vec = pin.computeGeneralizedGravity(self.model, self._data, np.asarray(q)).copy()
        return out

    def apply(self) -> Vec:
        """Command the gravity torque at the present position as servo_jf (plant level,
        bypassing the device checks) and return it."""
        tau = self.torque()
        self.arm.command_effort(np.clip(tau, -self.arm.ftmax, self.arm.ftmax))
        return tau
