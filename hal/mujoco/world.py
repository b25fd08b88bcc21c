"""`SimWorld`: the simulated dVRK (MTM, PSM, phantom on its support, trocar) stepped at 1 kHz.

One tick = [motor efforts from the commands (servo_jf, or servo_jp through each arm's PID)]
→ `mj_step2` (forces, constraint solve, integration) → read the tool–tissue contact force
→ move the phantom mocap to the new time → `mj_step1` (kinematics, collisions at the new
state). So between ticks, positions, velocities, site poses and contacts all belong to the
same instant `time_s`, and `contact_force_n` is the force that acted over the last tick.

The MTM gets no automatic gravity compensation (the master service commands it); see
`gravity.py` for a helper. The hand force is applied at the MTM tool point (the handle,
where the last four MTM axes meet) through `xfrc_applied` of the handle's body.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from hal.mujoco.arm_plant import ArmPlant
from hal.mujoco.clock import LockstepClock
from hal.mujoco.errors import SimulationFaultError
from hal.mujoco.phantom_motion import PhantomTrajectory
from hal.mujoco.scenario import Scenario, arm_description
from hal.mujoco.world_mjcf import (
    GRAVITY_M_PER_S2,
    INDENT_JOINT,
    PHANTOM_BODY,
    arm_prefix,
    tip_geom_name,
    world_mjcf,
)

Vec = NDArray[np.float64]
_BAD = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


class SimWorld:
    """The MuJoCo world of one scenario.

    Attributes:
        model, data: the MuJoCo model and data (read them, do not step them yourself).
        mtm, psm: the two arms (`ArmPlant`), also `arms[name]`.
        clock: lockstep clock, advanced by `step` (now_s = tick · dt_s).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.dt_s = scenario.dt_s
        self.xml = world_mjcf(scenario)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self.clock = LockstepClock(self.dt_s)
        self.mtm = ArmPlant(
            m, d, scenario.mtm, arm_description("mtm"), arm_prefix(scenario.mtm.name), self.dt_s
        )
        self.psm = ArmPlant(
            m, d, scenario.psm, arm_description("psm"), arm_prefix(scenario.psm.name), self.dt_s
        )
        self.arms = {self.mtm.name: self.mtm, self.psm.name: self.psm}
        self._tip_geom = mujoco.mj_name2id(
            m, mujoco.mjtObj.mjOBJ_GEOM, tip_geom_name(scenario.psm.name)
        )
        phantom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PHANTOM_BODY)
        self._mocap = int(m.body_mocapid[phantom])
        # (3,) phantom frame position [m], world; a view into MjData
        self.phantom_position_m: Vec = d.mocap_pos[self._mocap]
        indent = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, INDENT_JOINT)
        self._indent_qpos = int(m.jnt_qposadr[indent])
        self.phantom_rotation: Vec = scenario.phantom.pose.rotation()  # (3, 3), constant
        self.phantom_trajectory = PhantomTrajectory(
            scenario.phantom.pose.position_m, scenario.phantom_motion
        )
        # Hand force: applied at the tool site, expressed at the handle body's COM.
        self._hand_xfrc: Vec = d.xfrc_applied[self.mtm.tool_body]
        self._handle_com: Vec = d.xipos[self.mtm.tool_body]
        self.hand_force_n = np.zeros(3)  # (3,) MTM base frame, applied over the next tick
        self.contact_force_n = np.zeros(3)  # (3,) tissue on tool, PSM base frame, last tick
        self._contact_world = np.zeros(3)
        self._wrench6 = np.zeros(6)
        self._warnings = [d.warning[w] for w in _BAD]
        self.fault = ""
        self.reset()

    # --- lifecycle ---------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the scenario's initial state at t = 0 (q0, at rest, efforts zero)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.mtm.qpos[:] = self.scenario.mtm.q0
        self.psm.qpos[:] = self.scenario.psm.q0
        for arm in self.arms.values():
            arm.command_effort(np.zeros(arm.n))
            arm.applied_effort[:] = 0.0
        self.hand_force_n[:] = 0.0
        self._hand_xfrc[:] = 0.0
        self.contact_force_n[:] = 0.0
        self.clock.reset()
        self.phantom_position_m[:] = self.phantom_trajectory.position_at(0.0)
        self.fault = ""
        mujoco.mj_forward(m, d)

    # --- time ----------------------------------------------------------------------------

    @property
    def tick(self) -> int:
        return self.clock.tick

    @property
    def time_s(self) -> float:
        return self.clock.now_s()

    def step(self, n: int = 1) -> None:
        """Advance n ticks of dt_s; raises SimulationFaultError if MuJoCo reports instability."""
        m, d = self.model, self.data
        mtm, psm = self.mtm, self.psm
        for _ in range(n):
            t = self.clock.now_s()
            mtm.write_ctrl(t)
            psm.write_ctrl(t)
            mujoco.mj_step2(m, d)
            self._read_contact_force()
            self.clock.advance()
            if not self.phantom_trajectory.is_static:
                self.phantom_position_m[:] = self.phantom_trajectory.position_at(self.time_s)
            mujoco.mj_step1(m, d)
            w = self._warnings
            if w[0].number or w[1].number or w[2].number:
                self.fault = f"MuJoCo reported an unstable state at t = {self.time_s:.3f} s"
                raise SimulationFaultError(self.fault)

    # --- hand force ----------------------------------------------------------------------

    def set_hand_force(self, force_n: Vec) -> None:
        """The surgeon's hand force (3,) in [N], MTM base frame, at the MTM tool point; it
        acts from the next step on, until changed."""
        f = self.hand_force_n
        f[:] = force_n
        xfrc = self._hand_xfrc
        fw = self.mtm.rotation_base_to_world @ f
        xfrc[:3] = fw
        # Moment about the body COM of a force at the tool point: r × f.
        r = self.mtm.tool_position_world - self._handle_com
        xfrc[3] = r[1] * fw[2] - r[2] * fw[1]
        xfrc[4] = r[2] * fw[0] - r[0] * fw[2]
        xfrc[5] = r[0] * fw[1] - r[1] * fw[0]

    def refresh_hand_force(self) -> None:
        """Re-apply the present hand force at the handle's new pose (the moment arm moves)."""
        self.set_hand_force(self.hand_force_n)

    # --- contact and phantom -------------------------------------------------------------

    def _read_contact_force(self) -> None:
        """Tissue force on the tool over the step just solved, into contact_force_n."""
        fw = self._contact_world
        fw[:] = 0.0
        ncon = self.data.ncon
        if ncon:
            m, d, w, tip = self.model, self.data, self._wrench6, self._tip_geom
            contact = d.contact
            geom1, frames = contact.geom1, contact.frame
            geom2 = contact.geom2
            for i in range(ncon):
                on_geom1 = geom1[i] == tip
                if not on_geom1 and geom2[i] != tip:
                    continue  # not the tool (the collision filter makes this unreachable)
                mujoco.mj_contactForce(m, d, i, w)
                # w is geom1's force on geom2 in the contact frame (rows: normal, t1, t2).
                f = w[:3] @ frames[i].reshape(3, 3)
                if on_geom1:
                    fw -= f
                else:
                    fw += f
        self.contact_force_n[:] = self.psm.rotation_base_to_world.T @ fw

    def phantom_pose(self) -> Vec:
        """(4, 4) phantom frame (undisturbed top-surface centre) in the world."""
        T = np.eye(4)
        T[:3, :3] = self.phantom_rotation
        T[:3, 3] = self.phantom_position_m
        return T

    def surface_displacement_m(self) -> float:
        """Displacement of the compliant surface along the slab normal, [m] (< 0 pressed)."""
        return float(self.data.qpos[self._indent_qpos])

    # --- frames --------------------------------------------------------------------------

    def gravity_in_base(self, arm_name: str) -> Vec:
        """(3,) gravity [m/s²] in an arm's base frame (for a pinocchio model of the arm)."""
        out: Vec = self.arms[arm_name].rotation_base_to_world.T @ np.array(GRAVITY_M_PER_S2)
        return out

    def rotation_psm_base_from_mtm_base(self) -> Vec:
        """(3, 3) R_sm: MTM-base directions in the PSM base frame (teleoperation registration
        such that a hand motion and the tool motion agree in the world)."""
        out: Vec = self.psm.rotation_base_to_world.T @ self.mtm.rotation_base_to_world
        return out
