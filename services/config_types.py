"""Field types shared by the services' configurations (pydantic): values that set motion
or force limits must be finite and within range, and a rotation must be one.

Pydantic names the field in every error; these types add the valid range or the rule.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import AfterValidator, Field

ROTATION_TOLERANCE = 1e-6  # on RᵀR − I, entry-wise
IDENTITY_ROW_MAJOR = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _check_rotation(values: tuple[float, ...]) -> tuple[float, ...]:
    R = np.array(values, dtype=np.float64).reshape(3, 3)
    if not (
        np.isfinite(R).all()
        and np.allclose(R.T @ R, np.eye(3), atol=ROTATION_TOLERANCE)
        and np.linalg.det(R) > 0.0
    ):
        raise ValueError(
            f"{values} is not a rotation matrix; valid: 9 numbers, row-major, orthonormal "
            f"to {ROTATION_TOLERANCE:g}, det +1"
        )
    return values


RotationRowMajor = Annotated[
    tuple[float, ...],
    Field(min_length=9, max_length=9, description="(3, 3) rotation, row-major"),
    AfterValidator(_check_rotation),
]

# Any coordinate of a position the services exchange, in [m]: far beyond either arm's
# reach (< 1 m from its base); the wire bounds positions by it (pvf.messages).
POSITION_LIMIT_M = 10.0

# A position in a robot's base frame: finite and within a workspace of ±2 m.
WorkspaceCoordinate = Annotated[float, Field(ge=-2.0, le=2.0, allow_inf_nan=False)]
Position3 = tuple[WorkspaceCoordinate, WorkspaceCoordinate, WorkspaceCoordinate]

# A joint rate limit: positive (a negative limit would drive the joint, not bound it).
JointSpeedLimit = Annotated[float, Field(gt=0.0, le=20.0, allow_inf_nan=False)]
