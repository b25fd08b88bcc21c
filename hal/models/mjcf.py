"""MJCF (MuJoCo XML) of an `ArmDescription`, from the same joint-frame tree as pinocchio.

Body k+1 of the chain is pinocchio's joint frame k (`dh.chain_placements`): its pose in the
parent body is the joint placement, its joint (hinge or slide) acts along local z through the
body origin, and its `<inertial>` is the link inertia moved into that frame
(`dh.link_inertia_in_body`), so MuJoCo and pinocchio see identical kinematics and inertias.

Names (all prefixed): bodies `base`, `link1` .. `linkn`; joints and their torque motors carry
the joint names of the description; sites `dh_0` .. `dh_n` (the DH frames) and `tool`.

A world that includes the fragment must use `<compiler angle="radian"/>` (joint ranges are
written in radians) and must not set `inertiafromgeom="true"` (the visual geoms carry no
intended mass; the explicit `<inertial>` elements are the model). See `COMPILER_ATTRIBUTES`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from hal.models.description import ArmDescription
from hal.models.dh import TOOL_FRAME, chain_placements, dh_frame_name, link_inertia_in_body

COMPILER_ATTRIBUTES: dict[str, str] = {"angle": "radian", "inertiafromgeom": "auto"}
_MIN_CAPSULE_LENGTH = 1e-6  # [m]; shorter link segments get a sphere


@dataclass(frozen=True)
class ArmMjcf:
    """MJCF text of one arm: `body_xml` goes under `<worldbody>` (or any body), the motor
    elements of `actuator_xml` go under `<actuator>`."""

    body_xml: str
    actuator_xml: str


def _num(x: float) -> str:
    return repr(float(x))  # shortest string that round-trips the double exactly


def _vec(v: np.ndarray) -> str:
    return " ".join(_num(x) for x in np.ravel(v))


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > max(R[0, 0], R[1, 1], R[2, 2]):
        w = 0.5 * np.sqrt(1.0 + t)
        q = [
            w,
            (R[2, 1] - R[1, 2]) / (4 * w),
            (R[0, 2] - R[2, 0]) / (4 * w),
            (R[1, 0] - R[0, 1]) / (4 * w),
        ]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 0.5 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / (4 * s)
        q[1 + i] = s
        q[1 + j] = (R[j, i] + R[i, j]) / (4 * s)
        q[1 + k] = (R[k, i] + R[i, k]) / (4 * s)
    quat = np.array(q)
    return quat / np.linalg.norm(quat)


def _pose(el: ET.Element, T: np.ndarray) -> None:
    el.set("pos", _vec(T[:3, 3]))
    el.set("quat", _vec(quat_wxyz(T[:3, :3])))


def _visual(parent: ET.Element, start: np.ndarray, end: np.ndarray, radius: float) -> None:
    geom = ET.SubElement(parent, "geom", contype="0", conaffinity="0", group="1")
    geom.set("rgba", "0.7 0.7 0.75 1")
    if np.linalg.norm(end - start) < _MIN_CAPSULE_LENGTH:
        geom.set("type", "sphere")
        geom.set("pos", _vec(start))
        geom.set("size", _num(radius))
    else:
        geom.set("type", "capsule")
        geom.set("fromto", _vec(np.concatenate([start, end])))
        geom.set("size", _num(radius))


def _site(parent: ET.Element, name: str, T: np.ndarray, group: str) -> None:
    site = ET.SubElement(parent, "site", name=name, size="0.004", group=group)
    _pose(site, T)


def arm_mjcf(
    desc: ArmDescription,
    *,
    prefix: str = "",
    transform_base_to_world: np.ndarray | None = None,
    visual_radius: float = 0.008,
) -> ArmMjcf:
    """The arm's body tree and motors, names prefixed, base placed at transform_base_to_world
    ((4, 4), pose of the arm base frame in the parent body, e.g. a PSM's RCM at a trocar)."""
    T_base = np.eye(4) if transform_base_to_world is None else np.asarray(transform_base_to_world)
    pl = chain_placements(desc)
    n = desc.n_joints
    base = ET.Element("body", name=f"{prefix}base")
    _pose(base, T_base)
    _site(base, f"{prefix}{dh_frame_name(0)}", pl.dh_in_body[0], group="4")
    parent = base
    for k, joint in enumerate(desc.joints):
        body = ET.SubElement(parent, "body", name=f"{prefix}link{k + 1}")
        _pose(body, pl.joint_in_parent[k])
        mass, com, inertia = link_inertia_in_body(desc, k, pl)
        ET.SubElement(
            body,
            "inertial",
            pos=_vec(com),
            mass=_num(mass),
            fullinertia=_vec(inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]),
        )
        ET.SubElement(
            body,
            "joint",
            name=f"{prefix}{joint.name}",
            type="hinge" if joint.type == "revolute" else "slide",
            pos="0 0 0",
            axis="0 0 1",
            limited="true",
            range=f"{_num(joint.qmin)} {_num(joint.qmax)}",
            damping=_num(joint.damping),
            frictionloss=_num(joint.coulomb_friction),
            armature=_num(joint.armature),
        )
        end = pl.joint_in_parent[k + 1][:3, 3] if k + 1 < n else pl.tool_in_body[:3, 3]
        _visual(body, np.zeros(3), end, visual_radius)
        _site(body, f"{prefix}{dh_frame_name(k + 1)}", pl.dh_in_body[k + 1], group="4")
        parent = body
    _site(parent, f"{prefix}{TOOL_FRAME}", pl.tool_in_body, group="0")

    motors = [
        ET.Element(
            "motor",
            name=f"{prefix}{j.name}",
            joint=f"{prefix}{j.name}",
            gear="1",
            ctrllimited="true",
            ctrlrange=f"{_num(-j.ftmax)} {_num(j.ftmax)}",
        )
        for j in desc.joints
    ]
    ET.indent(base)
    return ArmMjcf(
        body_xml=ET.tostring(base, encoding="unicode"),
        actuator_xml="\n".join(ET.tostring(m, encoding="unicode") for m in motors),
    )


def standalone_mjcf(
    desc: ArmDescription,
    *,
    prefix: str = "",
    transform_base_to_world: np.ndarray | None = None,
    timestep: float = 0.001,
) -> str:
    """A minimal MuJoCo world with this arm alone: gravity -z 9.81 m/s², timestep in [s]."""
    arm = arm_mjcf(desc, prefix=prefix, transform_base_to_world=transform_base_to_world)
    compiler = " ".join(f'{k}="{v}"' for k, v in COMPILER_ATTRIBUTES.items())
    return (
        f'<mujoco model="{desc.name}">\n'
        f"<compiler {compiler}/>\n"
        f'<option timestep="{_num(timestep)}" gravity="0 0 -9.81"/>\n'
        f"<worldbody>\n{arm.body_xml}\n</worldbody>\n"
        f"<actuator>\n{arm.actuator_xml}\n</actuator>\n"
        "</mujoco>\n"
    )
