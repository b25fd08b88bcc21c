"""Robot descriptions of the dVRK arms (MTM, PSM): one YAML source feeding DH kinematics,
pinocchio and MuJoCo."""

from hal.models.description import (
    ArmDescription,
    DescriptionError,
    JawDescription,
    JointDescription,
    JointVectorError,
    LinkInertia,
    ModelError,
    load_arm,
    parse_arm,
)
from hal.models.dh import TOOL_FRAME, dh_frame_name, fk_frames, fk_tool
from hal.models.mjcf import ArmMjcf, arm_mjcf, standalone_mjcf
from hal.models.pinocchio_model import build_model

__all__ = [
    "TOOL_FRAME",
    "ArmDescription",
    "ArmMjcf",
    "DescriptionError",
    "JawDescription",
    "JointDescription",
    "JointVectorError",
    "LinkInertia",
    "ModelError",
    "arm_mjcf",
    "build_model",
    "dh_frame_name",
    "fk_frames",
    "fk_tool",
    "load_arm",
    "parse_arm",
    "standalone_mjcf",
]
