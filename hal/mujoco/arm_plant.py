"""One simulated arm inside `SimWorld`: its MuJoCo addresses, command mode and joint PID.

The arm is driven either by joint efforts (servo_jf) or by positions (servo_jp) tracked by
the arm's own PID; either way the effort written to MuJoCo is clamped to ±ftmax and kept as
the measured effort. Poses are in the arm's base frame: the `tool` site of `arm_mjcf` is
DH frame n times the tool offset (MTM: DH frame 7; PSM: DH frame 6 · tool-tip rotation).
"""

from __future__ import annotations

from enum import StrEnum

import mujoco
import numpy as np
from numpy.typing import NDArray

from hal.models import TOOL_FRAME, ArmDescription
from hal.mujoco.pid import JointPid
from hal.mujoco.scenario import ArmSetup

Vec = NDArray[np.float64]


class ControlMode(StrEnum):
    """What the arm's motors follow."""

    EFFORT = "effort"  # servo_jf
    POSITION = "position"  # servo_jp through the joint PID


class ArmPlant:
    """Addresses and command state of one arm in a MuJoCo model (names `<prefix><joint>`)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        setup: ArmSetup,
        desc: ArmDescription,
        prefix: str,
        dt_s: float,
    ) -> None:
        self.name = setup.name
        self.desc = desc
        self.n = desc.n_joints
        jids = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + j)
            for j in desc.joint_names
        ]
        aids = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, prefix + j)
            for j in desc.joint_names
        ]
        q0, v0, a0 = (int(model.jnt_qposadr[jids[0]]), int(model.jnt_dofadr[jids[0]]), aids[0])
        n = self.n
        if (
            [int(model.jnt_qposadr[j]) for j in jids] != list(range(q0, q0 + n))
            or [int(model.jnt_dofadr[j]) for j in jids] != list(range(v0, v0 + n))
            or aids != list(range(a0, a0 + n))
        ):
            raise ValueError(f"{self.name}: joints or motors are not contiguous in the model")
        # Views into MjData: stable for the life of `data`.
        self.qpos: Vec = data.qpos[q0 : q0 + n]
        self.qvel: Vec = data.qvel[v0 : v0 + n]
        self.ctrl: Vec = data.ctrl[a0 : a0 + n]
        self.dof_slice = slice(v0, v0 + n)
        self.tool_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + TOOL_FRAME)
        self.tool_body = int(model.site_bodyid[self.tool_site])
        self.tool_position_world: Vec = data.site_xpos[self.tool_site]  # (3,) [m], a view
        self._tool_xmat: Vec = data.site_xmat[self.tool_site]
        T = setup.base.matrix()
        self.rotation_base_to_world: Vec = T[:3, :3].copy()
        self.base_position_m: Vec = T[:3, 3].copy()
        self.qmin, self.qmax, self.ftmax = desc.qmin, desc.qmax, desc.ftmax
        self.mode = ControlMode.EFFORT
        self.effort_command = np.zeros(n)  # (n,) servo_jf, already clamped
        self.applied_effort = np.zeros(n)  # (n,) what the motors applied in the last step
        self.pid = JointPid(setup.pid, self.ftmax, dt_s)
        self._p = np.zeros(3)
        self._R = np.zeros((3, 3))

    # --- commands (already validated and clamped by the caller) ------------------------

    def command_effort(self, effort: Vec) -> None:
        """servo_jf: joint efforts (n,) [N m | N] from the next step on."""
        self.effort_command[:] = effort
        self.mode = ControlMode.EFFORT

    def command_position(self, q_ref: Vec, t_s: float) -> None:
        """servo_jp: joint positions (n,) [rad | m] for the PID from the next step on."""
        self._position_mode(t_s)
        self.pid.set_reference(q_ref, t_s)

    def hold(self, t_s: float) -> None:
        """Hold: the PID keeps its setpoint (an effort-controlled arm: where it is now)."""
        self._position_mode(t_s)
        self.pid.hold()

    def _position_mode(self, t_s: float) -> None:
        """Hand the motors to the PID, holding the present joints if it did not have them."""
        if self.mode is not ControlMode.POSITION:
            self.pid.reset(self.qpos, t_s)
            self.mode = ControlMode.POSITION

    def write_ctrl(self, t_s: float) -> None:
        """Compute this step's motor efforts and write them to MuJoCo's ctrl."""
        if self.mode is ControlMode.POSITION:
            self.ctrl[:] = self.pid.effort(self.qpos, self.qvel, t_s)
        else:
            self.ctrl[:] = self.effort_command
        self.applied_effort[:] = self.ctrl

    # --- state ---------------------------------------------------------------------------

    def tool_position_in_base(self) -> Vec:
        """(3,) tool-frame origin in the base frame, [m]; a view, valid until the next call."""
        np.subtract(self.tool_position_world, self.base_position_m, out=self._p)
        self._p[:] = self.rotation_base_to_world.T @ self._p
        return self._p

    def tool_pose_in_base(self) -> Vec:
        """(4, 4) tool frame in the base frame (a new array)."""
        T = np.eye(4)
        T[:3, 3] = self.tool_position_in_base()
        T[:3, :3] = self.rotation_base_to_world.T @ self._tool_xmat.reshape(3, 3)
        return T

    def tool_velocity_in_base(self, model: mujoco.MjModel, data: mujoco.MjData) -> Vec:
        """(6,) tool-frame twist in the base frame: linear [m/s] then angular [rad/s]."""
        v = np.zeros(6)  # MuJoCo order: angular, linear; world axes at the site origin
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, self.tool_site, v, 0)
        Rt = self.rotation_base_to_world.T
        out: Vec = np.concatenate([Rt @ v[3:], Rt @ v[:3]])
        return out

    def world_to_base(self, v_world: Vec) -> Vec:
        """A world-frame vector (3,) in the base frame (a new array)."""
        out: Vec = self.rotation_base_to_world.T @ v_world
        return out
