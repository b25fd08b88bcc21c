"""Pure-numpy Denavit–Hartenberg kinematics of an `ArmDescription` (standard and modified).

Conventions (as in the dVRK's cisst robDH):
- standard (distal):  A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i); joint i moves about/along z_{i-1}.
- modified (proximal): A_i = Rx(α_i) Tx(a_i) Rz(θ_i) Tz(d_i); joint i moves about/along z_i.
Frame 0 is the arm base; frame i = A_1 … A_i. Units: [m], [rad].

`chain_placements` maps the table onto a tree of joint frames whose joint motion is a pure
rotation about / translation along local z with q = robot q. Both the pinocchio model and
the MJCF are built from it, so they see the same body frames; `fk_frames` multiplies the DH
matrices directly and serves as the independent reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hal.models.description import ArmDescription, JointDescription, JointVectorError

TOOL_FRAME = "tool"


def dh_frame_name(i: int) -> str:
    """Name of DH frame i (0 = base) in pinocchio frames and MJCF sites."""
    return f"dh_{i}"


def rot_x(angle: float) -> np.ndarray:
    """(4, 4) rotation about x by angle [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(angle: float) -> np.ndarray:
    """(4, 4) rotation about z by angle [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    """(4, 4) translation by (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_transform(convention: str, alpha: float, a: float, d: float, theta: float) -> np.ndarray:
    """(4, 4) transform of DH frame i in frame i-1 for one table row."""
    if convention == "standard":
        return rot_z(theta) @ trans(0.0, 0.0, d) @ trans(a, 0.0, 0.0) @ rot_x(alpha)
    if convention == "modified":
        return rot_x(alpha) @ trans(a, 0.0, 0.0) @ rot_z(theta) @ trans(0.0, 0.0, d)
    raise ValueError(f"unknown DH convention '{convention}'; valid: 'standard', 'modified'")


def joint_theta_d(joint: JointDescription, q: float) -> tuple[float, float]:
    """(θ [rad], d [m]) of one DH row at joint value q: q + offset gives θ or d."""
    if joint.type == "revolute":
        return q + joint.offset, joint.d
    return 0.0, joint.d + q + joint.offset


def check_q(desc: ArmDescription, q: np.ndarray) -> np.ndarray:
    """q as a float (n,) array; raises JointVectorError on wrong shape or non-finite values."""
    q = np.asarray(q, dtype=float)
    if q.shape != (desc.n_joints,):
        raise JointVectorError(
            f"{desc.name}: joint vector must have shape ({desc.n_joints},) for joints "
            f"{list(desc.joint_names)}; got shape {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise JointVectorError(f"{desc.name}: joint vector must be finite; got {q.tolist()}")
    return q


def fk_frames(desc: ArmDescription, q: np.ndarray) -> np.ndarray:
    """(n+1, 4, 4) DH frames 0..n in the base frame (frame 0 = identity)."""
    q = check_q(desc, q)
    frames = np.empty((desc.n_joints + 1, 4, 4))
    frames[0] = np.eye(4)
    for i, (joint, qi) in enumerate(zip(desc.joints, q, strict=True)):
        theta, d = joint_theta_d(joint, float(qi))
        A = dh_transform(desc.convention, joint.alpha, joint.a, d, theta)
        frames[i + 1] = frames[i] @ A
    return frames


def fk_tool(desc: ArmDescription, q: np.ndarray) -> np.ndarray:
    """(4, 4) tool frame in the base frame: last DH frame times the tool offset."""
    return fk_frames(desc, q)[-1] @ desc.transform_tool_to_last


@dataclass(frozen=True)
class ChainPlacements:
    """Constant placements of a joint-frame tree equivalent to the DH chain.

    Joint frame k (k = 0..n-1, of DH joint k+1) moves by Rz(q_k) or Tz(q_k) about/along its
    own z axis. Standard DH: joint frame k is DH frame k rotated by the joint (the joint
    sits at the proximal frame), so DH frame k+1 = joint frame k · A_{k+1}(q=0).
    Modified DH: joint frame k is DH frame k+1 itself.
    """

    joint_in_parent: np.ndarray  # (n, 4, 4) joint frame k at q_k = 0 in joint frame k-1 (or base)
    dh_in_body: np.ndarray  # (n+1, 4, 4) DH frame i in base (i = 0) or joint frame i-1
    tool_in_body: np.ndarray  # (4, 4) tool frame in joint frame n-1


def chain_placements(desc: ArmDescription) -> ChainPlacements:
    """Bake the DH offsets and constant parameters into joint-frame placements."""
    n = desc.n_joints
    rows_at_zero = np.empty((n, 4, 4))  # A_{k+1}(q = 0), offsets included
    for k, j in enumerate(desc.joints):
        theta, d = joint_theta_d(j, 0.0)
        rows_at_zero[k] = dh_transform(desc.convention, j.alpha, j.a, d, theta)
    joint_in_parent = np.empty((n, 4, 4))
    dh_in_body = np.empty((n + 1, 4, 4))
    dh_in_body[0] = np.eye(4)
    if desc.convention == "standard":
        # Rz(q) and Tz(q) commute with the leading Rz(θ) Tz(d), so A(q) = motion(q) · A(0).
        joint_in_parent[0] = np.eye(4)
        joint_in_parent[1:] = rows_at_zero[:-1]
        dh_in_body[1:] = rows_at_zero
    else:
        # Rz(q) and Tz(q) commute with the trailing Rz(θ) Tz(d), so A(q) = A(0) · motion(q).
        joint_in_parent[:] = rows_at_zero
        dh_in_body[1:] = np.eye(4)
    tool_in_body = dh_in_body[n] @ desc.transform_tool_to_last
    return ChainPlacements(joint_in_parent, dh_in_body, tool_in_body)


def link_inertia_in_body(
    desc: ArmDescription, k: int, placements: ChainPlacements | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Link k+1's (mass [kg], COM (3,) [m], inertia about COM (3, 3) [kg m²]) in joint frame k.

    The description gives them in DH frame k+1; this rotates and shifts them into the body
    (joint) frame that pinocchio and MuJoCo use.
    """
    pl = placements if placements is not None else chain_placements(desc)
    link = desc.joints[k].link
    T = pl.dh_in_body[k + 1]
    R = T[:3, :3]
    com = R @ np.array(link.com) + T[:3, 3]
    inertia = R @ link.inertia_matrix @ R.T
    return link.mass, com, 0.5 * (inertia + inertia.T)
