"""dVRK-style teleoperation logic (mtsTeleOperationPSM, SPEC §7), pure.

Positions are relative and scaled (psm_p = psm_p0 + scale · R_sm (mtm_p − mtm_p0));
orientation is absolute (psm_R = R_sm · mtm_R · alignment_offset). Following starts only
once the operator is present and the orientations agree within ``align_tolerance_rad``;
on clutch the PSM holds and, on release, the anchors are taken again, so the map changes
its offsets but not its scale or rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from services.slave.teleop_map import TeleopMap

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]


class TeleopState(StrEnum):
    """Where the teleoperation is."""

    DISABLED = "disabled"  # no operator, or the master stream is stale: the PSM holds
    ALIGNING = "aligning"  # operator present, orientations not yet within tolerance
    FOLLOWING = "following"
    CLUTCHED = "clutched"  # the PSM holds, the MTM floats


class TeleopConfig(BaseModel):
    """Teleoperation parameters (dVRK defaults)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scale: float = Field(0.2, ge=0.01, le=1.0, description="position scale, in [0.01, 1]")
    align_tolerance_rad: float = Field(math.radians(5.0), gt=0.0, le=math.pi)
    align_orientation: bool = Field(True, description="require alignment before following")
    relative_orientation: bool = Field(
        False,
        description="take the alignment offset at each engage (dVRK 'align_mtm: false'), "
        "instead of requiring the MTM to be aligned to the PSM",
    )


class TeleopOutput(NamedTuple):
    """What the slave should do this tick.

    Attributes:
        state: Teleoperation state.
        target_position_m: PSM tool-tip target (3,), PSM base frame, or None to hold.
        target_rotation: PSM tool-tip target rotation (3, 3), or None to hold.
        teleop_map: The master ↔ slave position map now in force.
        alignment_error_rad: Angle between the mapped MTM and the PSM orientations.
    """

    state: TeleopState
    target_position_m: Vec3 | None
    target_rotation: Mat3 | None
    teleop_map: TeleopMap
    alignment_error_rad: float


def rotation_angle(R: Mat3) -> float:
    """Angle in [rad] of the rotation ``R`` (3, 3)."""
    trace = float(R[0, 0]) + float(R[1, 1]) + float(R[2, 2])  # np.trace, minus its overhead
    return math.acos(max(-1.0, min(1.0, 0.5 * (trace - 1.0))))


@dataclass
class TeleopCore:
    """The state machine; call :meth:`update` every teleoperation tick (1 kHz)."""

    config: TeleopConfig = field(default_factory=TeleopConfig)
    rotation_slave_from_master: Mat3 = field(default_factory=lambda: np.eye(3))
    alignment_offset: Mat3 = field(default_factory=lambda: np.eye(3))
    state: TeleopState = TeleopState.DISABLED
    _map: TeleopMap | None = field(default=None, init=False, repr=False)

    def update(
        self,
        mtm_position_m: Vec3,
        mtm_rotation: Mat3,
        psm_position_m: Vec3,
        psm_rotation: Mat3,
        clutch: bool,
        operator_present: bool,
        master_fresh: bool,
    ) -> TeleopOutput:
        """One tick. Poses are measured ones, each in its own arm's base frame."""
        R_sm = self.rotation_slave_from_master
        engaging = self.state in (TeleopState.DISABLED, TeleopState.CLUTCHED)
        if self.config.relative_orientation and engaging:
            self.alignment_offset = (R_sm @ mtm_rotation).T @ psm_rotation
        target_R = R_sm @ mtm_rotation @ self.alignment_offset
        align_err = rotation_angle(target_R.T @ psm_rotation)
        prev = self.state
        if not (operator_present and master_fresh):
            self.state = TeleopState.DISABLED
        elif clutch:
            self.state = TeleopState.CLUTCHED if prev is not TeleopState.DISABLED else prev
        elif prev is not TeleopState.FOLLOWING:
            # Engaging, also on a clutch release: the MTM floats while clutched and may
            # have turned (or the clutch was pressed while still aligning), so following
            # starts only once the orientations agree, as from disabled.
            aligned = (
                not self.config.align_orientation or align_err < self.config.align_tolerance_rad
            )
            self.state = TeleopState.FOLLOWING if aligned else TeleopState.ALIGNING
        if self.state is TeleopState.FOLLOWING and prev is not TeleopState.FOLLOWING:
            # (Re-)anchor: the PSM starts from where it is, the MTM from where it is.
            self._map = TeleopMap(
                self.config.scale, R_sm, mtm_position_m.copy(), psm_position_m.copy()
            )
        if self._map is None:
            self._map = TeleopMap(
                self.config.scale, R_sm, mtm_position_m.copy(), psm_position_m.copy()
            )
        if self.state is TeleopState.FOLLOWING:
            return TeleopOutput(
                self.state, self._map.to_slave(mtm_position_m), target_R, self._map, align_err
            )
        return TeleopOutput(self.state, None, None, self._map, align_err)
