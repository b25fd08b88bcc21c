"""Typed, validated robot descriptions (DH table, limits, link inertias) loaded from YAML.

The YAML files next to this module (`mtm.yaml`, `psm.yaml`) are the single source of truth
for the kinematics and dynamics of the simulated dVRK arms: the pinocchio model
(`pinocchio_model.py`), the MuJoCo MJCF (`mjcf.py`) and the pure-numpy DH forward
kinematics (`dh.py`) are all generated from an `ArmDescription`.

Joint value convention (dVRK, SPEC §7): q + offset gives θ (revolute) or d (prismatic);
for a prismatic joint the table's d is added too (it is 0 in the dVRK tables).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, model_validator

from hal.config_io import format_validation_errors, load_yaml

BUILTIN_ARMS: tuple[str, ...] = ("mtm", "psm")
_MODELS_DIR = Path(__file__).resolve().parent
_ROTATION_TOLERANCE = 1e-9

Real = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Positive = Annotated[float, Strict(), Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0.0, allow_inf_nan=False)]
Vector3 = tuple[Real, Real, Real]
Matrix3 = tuple[Vector3, Vector3, Vector3]
IDENTITY3: Matrix3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class ModelError(ValueError):
    """Base class of the errors raised by `hal.models`."""


class DescriptionError(ModelError):
    """A robot description file is missing, unreadable or invalid."""


class JointVectorError(ModelError):
    """A joint vector has the wrong shape or non-finite entries."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LinkInertia(_Frozen):
    """Rigid-body inertia of one link, expressed in that link's DH frame.

    mass in [kg]; com in [m], in the DH link frame; inertia in [kg m²] about the centre of
    mass, axes of the DH link frame, as (ixx, iyy, izz, ixy, ixz, iyz).
    """

    mass: Positive
    com: Vector3
    inertia: tuple[Real, Real, Real, Real, Real, Real]

    @model_validator(mode="after")
    def _physical(self) -> LinkInertia:
        eig = np.linalg.eigvalsh(self.inertia_matrix)
        if eig[0] <= 0.0:
            raise ValueError(
                f"inertia must be positive definite; eigenvalues {eig.tolist()} [kg m²]"
            )
        if eig[0] + eig[1] < eig[2] * (1.0 - 1e-12):
            raise ValueError(
                "inertia violates the triangle inequality (principal moments "
                f"{eig.tolist()}: each must be <= the sum of the other two)"
            )
        return self

    @property
    def inertia_matrix(self) -> np.ndarray:
        """(3, 3) inertia about the COM in [kg m²], DH link frame axes."""
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


class JointDescription(_Frozen):
    """One row of the DH table with its limits and joint-level dynamics.

    alpha, offset (revolute) in [rad]; a, d, offset (prismatic) in [m]. qmin, qmax in [rad]
    or [m]; ftmax in [N m] or [N]; damping in [N m s/rad] or [N s/m]; coulomb_friction in
    [N m] or [N]; armature (reflected rotor inertia) in [kg m²] or [kg].
    """

    name: Annotated[str, Field(min_length=1)]
    type: Literal["revolute", "prismatic"]
    alpha: Real
    a: Real
    d: Real
    offset: Real
    qmin: Real
    qmax: Real
    ftmax: Positive
    damping: NonNegative
    coulomb_friction: NonNegative
    armature: NonNegative = 0.0
    link: LinkInertia

    @model_validator(mode="after")
    def _limits_ordered(self) -> JointDescription:
        if not self.qmin < self.qmax:
            raise ValueError(
                f"qmin ({self.qmin}) must be < qmax ({self.qmax}) for joint '{self.name}'"
            )
        return self


class JawDescription(_Frozen):
    """Gripper jaw opening limits in [rad] (not part of the kinematic chain)."""

    qmin: Real
    qmax: Real

    @model_validator(mode="after")
    def _limits_ordered(self) -> JawDescription:
        if not self.qmin < self.qmax:
            raise ValueError(f"jaw qmin ({self.qmin}) must be < qmax ({self.qmax})")
        return self


class ArmDescription(_Frozen):
    """A serial arm: DH convention, joints base to tip, and the tool frame offset.

    The tool frame is DH frame n (the last) times (tool_rotation, tool_translation [m]).
    """

    name: Annotated[str, Field(min_length=1)]
    convention: Literal["standard", "modified"]
    parameters_source: str = ""
    joints: Annotated[tuple[JointDescription, ...], Field(min_length=1)]
    tool_rotation: Matrix3 = IDENTITY3
    tool_translation: Vector3 = (0.0, 0.0, 0.0)
    jaw: JawDescription | None = None
    # The names a dVRK console publishes for these joints where they differ from the
    # description's (dVRK 2.x PSMs: outer_yaw, ...): a measured_js under either is this arm.
    console_joint_names: tuple[str, ...] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> ArmDescription:
        names = [j.name for j in self.joints]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"joint names must be unique; duplicated: {duplicates}")
        console = self.console_joint_names
        if console is not None and (len(console) != len(names) or len(set(console)) != len(names)):
            raise ValueError(
                f"console_joint_names must be {len(names)} unique names, one per joint; "
                f"got {list(console)}"
            )
        R = np.array(self.tool_rotation)
        if (
            np.abs(R.T @ R - np.eye(3)).max() > _ROTATION_TOLERANCE
            or abs(np.linalg.det(R) - 1.0) > _ROTATION_TOLERANCE
        ):
            raise ValueError(
                "tool_rotation must be a rotation matrix (orthonormal, det +1) "
                f"to {_ROTATION_TOLERANCE}; got {R.tolist()}"
            )
        return self

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def qmin(self) -> np.ndarray:
        """(n,) lower joint limits in [rad] or [m]."""
        return np.array([j.qmin for j in self.joints])

    @property
    def qmax(self) -> np.ndarray:
        """(n,) upper joint limits in [rad] or [m]."""
        return np.array([j.qmax for j in self.joints])

    @property
    def ftmax(self) -> np.ndarray:
        """(n,) effort limits in [N m] or [N]."""
        return np.array([j.ftmax for j in self.joints])

    @property
    def transform_tool_to_last(self) -> np.ndarray:
        """(4, 4) tool frame in the last DH frame."""
        T = np.eye(4)
        T[:3, :3] = np.array(self.tool_rotation)
        T[:3, 3] = np.array(self.tool_translation)
        return T


def parse_arm(data: Any, source: str = "<data>") -> ArmDescription:
    """Validate an already-parsed mapping; raises DescriptionError naming the field."""
    if not isinstance(data, dict):
        raise DescriptionError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    try:
        return ArmDescription.model_validate(data)
    except ValidationError as err:
        raise DescriptionError(
            format_validation_errors(f"invalid robot description {source}", err)
        ) from err


def load_arm(name_or_path: str | Path) -> ArmDescription:
    """Load a built-in arm ("mtm", "psm") or a YAML file path; raises DescriptionError."""
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_ARMS:
        path = _MODELS_DIR / f"{name_or_path}.yaml"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise DescriptionError(
                f"no robot description '{name_or_path}': give one of {list(BUILTIN_ARMS)} "
                "or the path of an existing YAML file"
            )
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise DescriptionError(f"cannot read robot description {path}: {err}") from err
    except RecursionError:
        raise DescriptionError(f"cannot read robot description {path}: nested too deeply") from None
    return parse_arm(data, str(path))
