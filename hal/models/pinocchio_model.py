"""Pinocchio model of an `ArmDescription`, built programmatically (no URDF).

Joint frames follow `dh.chain_placements`: the DH offsets are baked into the joint
placements so pinocchio q equals robot q; every joint is a revolute RZ or prismatic PZ joint.
Link inertias are moved from their DH link frame into the joint (body) frame. Effort,
position limits, Coulomb friction, viscous damping and armature are copied into the model
(pinocchio's RNEA/CRBA include armature, not damping nor friction).

Named frames: joint and body frames (`link1` .. `linkn`) as a URDF parser would add them,
`dh_0` .. `dh_n` (the DH frames, `dh.dh_frame_name`) and `tool` (`dh.TOOL_FRAME`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hal.models.description import ArmDescription
from hal.models.dh import TOOL_FRAME, chain_placements, dh_frame_name, link_inertia_in_body

STANDARD_GRAVITY = (0.0, 0.0, -9.81)  # [m/s²] in the arm base frame, base z up


def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def build_model(
    desc: ArmDescription, gravity_in_base: tuple[float, float, float] = STANDARD_GRAVITY
) -> pin.Model:
    """A pinocchio Model with nq = nv = n joints, q = robot q.

    gravity_in_base: gravity [m/s²] expressed in the arm base frame; set it when the base is
    mounted rotated in the world (e.g. a tilted PSM).
    """
    model = pin.Model()
    model.name = desc.name
    pl = chain_placements(desc)
    op = pin.FrameType.OP_FRAME
    # DH frame 0 is the base, fixed to the universe joint (frame 0).
    frame = model.addFrame(pin.Frame(dh_frame_name(0), 0, 0, _se3(pl.dh_in_body[0]), op))
    parent = 0
    one = np.ones(1)
    for k, joint in enumerate(desc.joints):
        jmodel = pin.JointModelRZ() if joint.type == "revolute" else pin.JointModelPZ()
        jid = model.addJoint(
            parent,
            jmodel,
            _se3(pl.joint_in_parent[k]),
            joint.name,
            -joint.ftmax * one,
            joint.ftmax * one,
            np.full(1, -np.inf),
            np.full(1, np.inf),
            joint.qmin * one,
            joint.qmax * one,
            -joint.coulomb_friction * one,
            joint.coulomb_friction * one,
            joint.damping * one,
        )
        model.armature[model.idx_vs[jid]] = joint.armature
        mass, com, inertia = link_inertia_in_body(desc, k, pl)
        model.appendBodyToJoint(jid, pin.Inertia(mass, com, inertia), pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, frame)
        body_frame = model.addBodyFrame(f"link{k + 1}", jid, pin.SE3.Identity(), joint_frame)
        frame = model.addFrame(
            pin.Frame(dh_frame_name(k + 1), jid, body_frame, _se3(pl.dh_in_body[k + 1]), op)
        )
        parent = jid
    model.addFrame(pin.Frame(TOOL_FRAME, parent, frame, _se3(pl.tool_in_body), op))
    model.gravity = pin.Motion(np.array(gravity_in_base, dtype=float), np.zeros(3))
    return model


def frame_ids(model: pin.Model, n_joints: int) -> tuple[list[int], int]:
    """(ids of the DH frames 0..n, id of the tool frame) in `model`."""
    dh_ids = [model.getFrameId(dh_frame_name(i)) for i in range(n_joints + 1)]
    return dh_ids, model.getFrameId(TOOL_FRAME)
