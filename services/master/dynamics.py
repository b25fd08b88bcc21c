"""Joint-space dynamics and tool-point kinematics of the MTM, from pinocchio.

The same robot description feeds the simulator, so model and plant agree up to what the
description leaves out on purpose (joint friction, which the observer then sees).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hal.models.description import ArmDescription
from hal.models.pinocchio_model import build_model, frame_ids
from services.compiled import kernel, kernel_array

Vec = NDArray[np.float64]
Mat = NDArray[np.float64]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class DynamicsTerms(NamedTuple):
    """Everything one control tick needs, at (q, q̇), in the arm base frame.

    Attributes:
        B: Joint-space inertia (n, n) in [kg m²] / [kg].
        nle: C(q, q̇) q̇ + g(q) (n,) in [N m].
        g: Gravity torque g(q) (n,) in [N m].
        coriolis_T_qd: Cᵀ(q, q̇) q̇ (n,), for the momentum observer.
        J: Position Jacobian of the tool point (3, n), base frame.
        Jdot_qd: J̇ q̇ (3,) in [m/s²].
        x_m: Tool-point position (3,) in [m].
        xdot_m_per_s: Tool-point velocity (3,) in [m/s].
        R: Tool-frame rotation (3, 3).
    """

    B: Mat
    nle: Vec
    g: Vec
    coriolis_T_qd: Vec
    J: Mat
    Jdot_qd: Vec
    x_m: Vec
    xdot_m_per_s: Vec
    R: Mat


class ArmDynamics:
    """Pinocchio model of one arm with its tool frame; :meth:`terms` evaluates a state."""

    def __init__(self, desc: ArmDescription):
        self.desc = desc
        self.model = build_model(desc)
        self.data = self.model.createData()
        _, self.tool_id = frame_ids(self.model, desc.n_joints)
        # Views into pinocchio's data, taken once: its storage is allocated with the data
        # and every call in terms() writes into it in place, while each attribute access
        # builds a new view (~0.4 µs, ~1 µs for the frame placement) at 1 kHz.
        d = self.data
        self._M, self._nle, self._g, self._C = d.M, d.nle, d.g, d.C
        self._tool_placement = d.oMf[self.tool_id]

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nv)

    def terms(self, q: Vec, qd: Vec) -> DynamicsTerms:
        """All dynamic and kinematic terms at joint position ``q`` (n,), velocity ``qd`` (n,)."""
        m, d = self.model, self.data
        pin.computeAllTerms(m, d, q, qd)  # B (upper triangle), nle, g, J, kinematics
        pin.computeCoriolisMatrix(m, d, q, qd)
        J6 = pin.getFrameJacobian(m, d, self.tool_id, LWA)
        B, nle, g, coriolis_T_qd, J = _joint_terms(
            self._M, self._nle, self._g, self._C, kernel_array(qd), J6
        )
        # computeAllTerms already left the joint velocities and the accelerations at
        # q̈ = 0 in data (a second forwardKinematics(q, q̇, 0) gave identical numbers):
        # only the frame placements are missing.
        pin.updateFramePlacements(m, d)
        a_bias = pin.getFrameClassicalAcceleration(m, d, self.tool_id, LWA).linear  # J̇ q̇
        v = pin.getFrameVelocity(m, d, self.tool_id, LWA).linear
        oMf = self._tool_placement
        return DynamicsTerms(
            B=B,
            nle=nle,
            g=g,
            coriolis_T_qd=coriolis_T_qd,
            J=J,
            # Views into the fresh Motions these calls returned (each array keeps its
            # Motion alive, and nothing else holds it): no copy needed.
            Jdot_qd=a_bias,
            x_m=oMf.translation.copy(),
            xdot_m_per_s=v,
            R=oMf.rotation.copy(),
        )


@kernel
def _joint_terms(M, nle, g, C, qd, J6):  # type: ignore[no-untyped-def]
    """(B, nle, g, Cᵀ q̇, J) as fresh arrays from pinocchio's data, compiled (numba).

    B mirrored from the upper triangle that computeAllTerms fills (+ 0.0 turns −0 into
    +0, as summing the two triangles did), J the position rows of the frame Jacobian J6
    (6, n). One call instead of eight numpy operations: at 1 kHz, among the rest of the
    system, each of those cost 1–2.5 µs of cold caches, more than its arithmetic.
    """
    n = M.shape[0]
    B = np.empty((n, n))
    ct = np.empty(n)
    J = np.empty((3, n))
    for i in range(n):
        for j in range(n):
            B[i, j] = (M[i, j] if i <= j else M[j, i]) + 0.0
        acc = 0.0
        for k in range(n):
            acc += C[k, i] * qd[k]
        ct[i] = acc
    for i in range(3):
        for j in range(n):
            J[i, j] = J6[i, j]
    return B, nle.copy(), g.copy(), ct, J
