"""MJCF of the whole simulated world of a `Scenario`.

Contents: the MTM at its console and the PSM with its base origin (the remote centre of
motion) at the trocar point, both from `hal.models.arm_mjcf`; a colliding sphere at the PSM
tool frame (the jaws); the phantom, a mocap body (scripted motion) carrying a stiff support
block and, on a spring-damper slide joint along the slab normal, the slab itself.

Why a spring-mounted slab rather than a soft MuJoCo contact: a soft contact's force per
metre of penetration scales with the effective mass seen at the contact (it is specified as
an acceleration), so it would change with the arm's posture. The slide joint's stiffness and
damping are exact [N/m], [N s/m]; the tool–slab contact itself stays stiff, and the joint's
lower limit is the support under the slab.

Contacts use elliptic friction cones: with pyramidal cones MuJoCo softens the contact rows
by 2μ² (none at μ = 0), which made the light surface chatter on the tool.

Collision filtering: only the tool tip (contype 1, conaffinity 0) collides, and only with
the phantom geoms (contype 0, conaffinity 1), so every MuJoCo contact involves the tool.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from hal.models import TOOL_FRAME, arm_mjcf
from hal.models.mjcf import COMPILER_ATTRIBUTES, quat_wxyz
from hal.mujoco.scenario import Scenario, arm_description

GRAVITY_M_PER_S2 = (0.0, 0.0, -9.81)  # world frame
PHANTOM_BODY = "phantom"  # mocap body: the phantom frame (undisturbed top-surface centre)
SURFACE_BODY = "phantom_surface"
INDENT_JOINT = "phantom_indent"  # slide along the slab normal, q < 0 when pressed
SLAB_GEOM = "phantom_slab"
SUPPORT_GEOM = "phantom_support"
TROCAR_SITE = "trocar"
SUPPORT_MARGIN = 0.95  # the support stops the surface at this fraction of the thickness


def arm_prefix(name: str) -> str:
    """Prefix of an arm's MuJoCo names (bodies, joints, motors, sites)."""
    return f"{name}_"


def tip_geom_name(psm_name: str) -> str:
    return f"{arm_prefix(psm_name)}tip"


def _num(x: float) -> str:
    return repr(float(x))


def _vec(v: object) -> str:
    return " ".join(_num(x) for x in np.ravel(np.asarray(v, dtype=float)))


def _add_tool_tip(body_xml: str, prefix: str, radius_m: float, solref: str) -> str:
    """The PSM body tree with a colliding sphere centred at its tool frame."""
    root = ET.fromstring(body_xml)
    for body in root.iter("body"):
        site = body.find(f"site[@name='{prefix}{TOOL_FRAME}']")
        if site is not None:
            ET.SubElement(
                body,
                "geom",
                name=f"{prefix}tip",
                type="sphere",
                size=_num(radius_m),
                pos=site.get("pos", "0 0 0"),
                contype="1",
                conaffinity="0",
                friction="0 0 0",  # MuJoCo takes the max per component: the slab's rules
                solref=solref,
                rgba="0.9 0.6 0.1 1",
                group="0",
            )
            return ET.tostring(root, encoding="unicode")
    raise ValueError(f"no site '{prefix}{TOOL_FRAME}' in the PSM MJCF")  # a models bug


def _phantom_xml(scenario: Scenario) -> str:
    ph = scenario.phantom
    lx, ly, th = ph.size_m
    ts = ph.support_thickness_m
    T = ph.pose.matrix()
    solref = f"{_num(ph.contact_timeconst_s)} 1"
    m = ph.surface_mass_kg
    inertia = m / 12.0 * np.array([ly**2 + th**2, lx**2 + th**2, lx**2 + ly**2])
    return f"""
<body name="{PHANTOM_BODY}" mocap="true" pos="{_vec(T[:3, 3])}" quat="{_vec(quat_wxyz(T[:3, :3]))}">
  <geom name="{SUPPORT_GEOM}" type="box" size="{_vec([lx / 2, ly / 2, ts / 2])}"
        pos="0 0 {_num(-th - ts / 2)}" contype="0" conaffinity="1" solref="{solref}"
        friction="{_num(ph.friction)} 0.005 0.0001" rgba="0.5 0.5 0.55 1"/>
  <body name="{SURFACE_BODY}" gravcomp="1">
    <inertial pos="0 0 {_num(-th / 2)}" mass="{_num(m)}" diaginertia="{_vec(inertia)}"/>
    <joint name="{INDENT_JOINT}" type="slide" axis="0 0 1" limited="true"
           range="{_num(-SUPPORT_MARGIN * th)} {_num(th)}"
           stiffness="{_num(ph.stiffness_n_per_m)}" damping="{_num(ph.damping_n_s_per_m)}"
           solreflimit="{solref}"/>
    <geom name="{SLAB_GEOM}" type="box" size="{_vec([lx / 2, ly / 2, th / 2])}"
          pos="0 0 {_num(-th / 2)}" contype="0" conaffinity="1" solref="{solref}"
          friction="{_num(ph.friction)} 0.005 0.0001" rgba="0.9 0.55 0.55 1"/>
    <site name="{SURFACE_BODY}" pos="0 0 0" size="0.003" group="4"/>
  </body>
</body>"""


def world_mjcf(scenario: Scenario) -> str:
    """The MJCF text of the scenario's world (timestep = scenario.dt_s, Euler integrator)."""
    mtm_prefix, psm_prefix = arm_prefix(scenario.mtm.name), arm_prefix(scenario.psm.name)
    mtm = arm_mjcf(
        arm_description("mtm"),
        prefix=mtm_prefix,
        transform_base_to_world=scenario.mtm.base.matrix(),
    )
    psm = arm_mjcf(
        arm_description("psm"),
        prefix=psm_prefix,
        transform_base_to_world=scenario.psm.base.matrix(),
    )
    solref = f"{_num(scenario.phantom.contact_timeconst_s)} 1"
    psm_body = _add_tool_tip(psm.body_xml, psm_prefix, scenario.psm.tool_tip_radius_m, solref)
    compiler = " ".join(f'{k}="{v}"' for k, v in COMPILER_ATTRIBUTES.items())
    trocar = scenario.psm.base.position_m
    return f"""<mujoco model="passive_vf_{scenario.name}">
<compiler {compiler}/>
<option timestep="{_num(scenario.dt_s)}" gravity="{_vec(GRAVITY_M_PER_S2)}" integrator="Euler"
        cone="elliptic"/>
<visual><global offwidth="1280" offheight="960"/></visual>
<worldbody>
  <light pos="0 0 3" dir="0 0 -1" directional="true"/>
  <geom name="floor" type="plane" size="3 3 0.1" contype="0" conaffinity="0"
        rgba="0.3 0.3 0.3 1"/>
  <site name="{TROCAR_SITE}" pos="{_vec(trocar)}" size="0.005" rgba="0.1 0.8 0.1 1"/>
  {_phantom_xml(scenario)}
  {mtm.body_xml}
  {psm_body}
</worldbody>
<actuator>
{mtm.actuator_xml}
{psm.actuator_xml}
</actuator>
</mujoco>
"""
