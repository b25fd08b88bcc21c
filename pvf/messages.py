"""The project's own message schemas (SPEC §1), one module, versioned.

Every message is a frozen pydantic model carried as compact JSON (pydantic-core's
encoder and parser; ~µs per message at these sizes). Parsing validates types, array
lengths and finiteness (``allow_inf_nan=False``), so a subscriber that decodes with
:func:`decode` never acts on a malformed or non-finite sample. The JSON Schema of each
model is what the MCAP recorder registers, so Foxglove and the mcap CLI read the logs.

Bump ``SCHEMA_VERSION`` on any change to a message's wire form (a field added, removed,
renamed, retyped or re-bounded; ``tests/wire/test_schema_version.py`` fails until it is
bumped) and keep in :data:`READABLE_VERSIONS` the older versions whose messages still
parse as the current models (a field added since has a default), so that older logs stay
readable; decoders reject every other version, naming it.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hal.crtk import recent
from services.config_types import POSITION_LIMIT_M

SCHEMA_VERSION = 6
# Version 1 grew, unbumped, from its second form (e5df418) on by defaulted fields only
# (the services' input health, the master's meter id, fixture share and engine tank, the
# command's tank, the trocar's counters, the fixture origin): each of its messages parses
# as version 2, which is its last form, except a VFState whose last_error ran past the
# 256 characters version 2 caps it at (and a log of the very first form, dc1836e).
# Version 3 adds SlaveState.arm_ready (defaulted): version 2 messages parse as version 3.
# Version 4 adds MasterState.arm_ready and cut_stiffness_n_per_m (defaulted) and bounds
# positions and energies
# (MAX_POSITION_M, MAX_ENERGY_J): version 3 messages within them parse as version 4.
# Version 5 bounds FixtureCommandMsg.damping_n_s_per_m (≤ 1e3), now the least damping the
# master renders (the tank's charging damper), where version 4 sent the critical damping
# of the stiffness, unused: version 4 commands parse as version 5 and render as before.
# Version 6 adds TrocarState.untared (defaulted): version 5 messages parse as version 6
# (a version 5 reader refuses a version 6 TrocarState by its version, not field by field).
READABLE_VERSIONS = (1, 2, 3, 4, 5, 6)
MAX_ERROR_CHARS = 256  # of a reason on the wire (every last_error field)

# Every integer fits an int64 (what ROS 2, numpy and the logs' readers hold): an unbounded
# JSON integer would otherwise pass validation and fail far from the wire, in a reader.
INT64_MAX = 2**63 - 1
Int64 = Annotated[int, Field(le=INT64_MAX)]

Vec3 = Annotated[tuple[float, float, float], Field(description="(3,)")]
# Positions and energies are bounded far beyond anything the arms can reach or store, so
# that a schema-valid sample cannot overflow what is computed from it: a position at
# 1e200 m gave an infinite distance that killed the VF engine, and two work sums of
# ±1.5e308 J an infinite tank (fuzz findings). Forces and velocities are not: the
# producers' own estimates (the observer's f̂_h) may spike, and must not fail to publish.
MAX_POSITION_M = POSITION_LIMIT_M  # any coordinate [m]: an arm reaches < 1 m from its base
MAX_ENERGY_J = 1e9  # any energy or running sum of one [J]: a session's are below 1e4
Coordinate = Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
Position3 = Annotated[tuple[Coordinate, Coordinate, Coordinate], Field(description="(3,) [m]")]
Energy = Annotated[float, Field(ge=-MAX_ENERGY_J, le=MAX_ENERGY_J)]
StoredEnergy = Annotated[float, Field(ge=0.0, le=MAX_ENERGY_J)]
Mat3 = Annotated[
    tuple[float, float, float, float, float, float, float, float, float],
    Field(description="(3, 3) row-major"),
]


class MessageError(ValueError):
    """A sample that does not parse as its schema (wrong shape, type, version, non-finite)."""


class _Msg(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    v: Literal[1, 2, 3, 4, 5, 6] = 6  # SCHEMA_VERSION; accepted: READABLE_VERSIONS
    t_s: float = Field(description="sample time [s] on the system clock (sim or robot)")
    seq: Int64 = Field(ge=0, description="per-publisher sequence number")


class _ServiceState(_Msg):
    """A service's state, with what its inputs rejected and lost (:mod:`pvf.input_health`)."""

    inputs_rejected: Int64 = Field(
        0, ge=0, description="samples its inboxes rejected (malformed, non-finite, out of range)"
    )
    inputs_dropped: Int64 = Field(
        0, ge=0, description="in-order samples its queues dropped unread (full)"
    )
    inputs_last_error: str = Field(
        "", max_length=MAX_ERROR_CHARS, description="the newest rejection: '<key>: <reason>'"
    )


class MasterState(_ServiceState):
    """Master → VF engine, every 5 ms (the master runs at 1 kHz), master base frame."""

    x_m: Position3
    xdot_m_per_s: Vec3
    f_h_hat_n: Vec3 = Field(description="momentum-observer estimate of the hand force [N]")
    f_vf_n: Vec3 = Field(description="fixture force actually applied this tick [N]")
    spring_energy_j: StoredEnergy = Field(description="V of the rendered spring [J]")
    damping_power_w: float = Field(ge=0.0, description="power dissipated by the damper [W]")
    ticks: Int64 = Field(ge=1, description="master ticks metered so far")
    work_j: Energy = Field(description="running Σ f_vfᵀ Δx: energy given to the master [J]")
    dissipated_j: StoredEnergy = Field(description="running damper dissipation [J]")
    stiffness_n_per_m: float = Field(ge=0.0, description="stiffness rendered this tick")
    dt_s: float = Field(gt=0.0, description="tick period [s]")
    command_seq: Int64 = Field(ge=-1, description="seq of the fixture command used (-1: none)")
    command_fresh: bool = Field(description="False while the fixture command is stale")
    meter_id: Int64 = Field(0, ge=0, description="the port meter's id: new after a restart")
    fixture_share: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="least share of the fixture the joint limits let through since the last state",
    )
    cut_stiffness_n_per_m: float | None = Field(
        None,
        ge=0.0,
        description="least stiffness rendered on a tick the joints cut the fixture (or the "
        "cut's cap held it) since the last state [N/m]; None: no such tick",
    )
    engine_tank_j: Energy | None = Field(
        None,
        description="tank energy of the last fixture command received [J] (None: none yet): "
        "what a restarted engine goes on from",
    )
    arm_ready: bool = Field(
        True,
        description="the MTM's operating state lets the master command it (ENABLED, homed, "
        "not busy; never heard: True); False: the master sends it nothing, no fixture",
    )


class FixtureCommandMsg(_Msg):
    """VF engine → master (200 Hz): f = k P (x_d − x) − d P ẋ, master frame, with
    d = max(2 sqrt(m k), damping_n_s_per_m)."""

    x_d_m: Position3
    projector: Mat3
    stiffness_n_per_m: float = Field(ge=0.0)
    damping_n_s_per_m: float = Field(
        ge=0.0, le=1e3, description="least damping on the constrained axes [N s/m]"
    )
    tank_energy_j: Energy | None = Field(
        None,
        description="the engine's tank when it sent this [J]: the master keeps it for a "
        "restarted engine",
    )


class TrocarState(_Msg):
    """Trocar sensor service → VF engine: filtered tissue force on the tool, slave frame."""

    sample_t_s: float | None = Field(
        None,
        description="time of the raw sample the values come from [s] (older than t_s "
        "after rejected samples: watchdogs age this); None: t_s",
    )
    force_n: Vec3
    norm_n: float = Field(ge=0.0)
    contact: bool
    taring: bool
    untared: bool = Field(
        False,
        description="no bias known (a restarted service before a commanded tare): no "
        "contact is reported",
    )
    rejected: Int64 = Field(ge=0)
    tares_taken: Int64 = Field(0, ge=0)
    tares_refused: Int64 = Field(0, ge=0, description="asked for while in or near contact")
    tares_aborted: Int64 = Field(0, ge=0, description="a touch during the tare window")
    clock_restarts: Int64 = Field(0, ge=0, description="jumps of the sample clock")
    future_stamps: Int64 = Field(
        0, ge=0, description="raw samples stamped ahead of the clock (the next came back)"
    )
    wrong_frame: Int64 = Field(0, ge=0, description="raw wrenches in another frame (rejected)")
    inputs_dropped: Int64 = Field(
        0, ge=0, description="raw samples its queue dropped unread (full): the filter missed them"
    )
    last_error: str = Field(
        "", max_length=MAX_ERROR_CHARS, description="why the last rejected sample was"
    )


class SlaveState(_ServiceState):
    """Slave → VF engine: teleoperation state, tool tip and the master ↔ slave map."""

    teleop_state: Literal["disabled", "aligning", "following", "clutched"]
    tip_m: Position3 = Field(description="PSM tool tip, slave base frame [m]")
    scale: float = Field(ge=0.01, le=1.0, description="position scale (TeleopConfig's range)")
    rotation_slave_from_master: Mat3
    master_anchor_m: Position3
    slave_anchor_m: Position3
    arm_ready: bool = Field(
        True,
        description="the PSM's operating state lets the slave command it (ENABLED, homed, "
        "not busy; never heard: True); False: the slave sends it nothing",
    )


class ModeCommand(_Msg):
    """Operator → VF engine: requested mode."""

    mode: Literal["off", "pose", "geometry"]


class TareCommand(_Msg):
    """Operator → trocar sensor service: take the sensor's bias again (refused while the
    tool is in contact: the bias would absorb the tissue force)."""


class VFState(_ServiceState):
    """VF engine telemetry (200 Hz)."""

    mode: Literal["off", "pose", "geometry"]
    phase: Literal["no_fixture", "recording", "switching", "active"]
    fixture_version: Int64 = Field(ge=0)
    beta_space: float = Field(ge=0.0, le=1.0)
    beta_time: float = Field(ge=0.0, le=1.0)
    k_desired_n_per_m: float = Field(ge=0.0)
    k_n_per_m: float = Field(ge=0.0)
    stiffness_held: bool
    motion_scale: float = Field(ge=0.0, le=1.0)
    tank_energy_j: Energy
    tank_underflows: Int64 = Field(ge=0)
    n_points: Int64 = Field(ge=0)
    distance_m: float | None = Field(None, ge=0.0, le=4.0 * MAX_POSITION_M)
    last_error: str = Field(
        "", max_length=MAX_ERROR_CHARS, description="why the engine renders nothing now"
    )
    fixture_origin_m: Position3 | None = Field(None, description="fixture centre, slave frame [m]")


class FixtureGeometry(_Msg):
    """VF engine: a new fixture (on every fit), and a pose line as it tracks its fit
    (same version, every 0.5 s), slave frame, for plots and logs."""

    version: Int64 = Field(ge=0)
    kind: Literal["line", "curve"]
    samples_m: tuple[Position3, ...] = Field(description="points along Γ(s), s uniform in [0, 1]")
    points_m: tuple[Position3, ...] = Field(
        description="the interaction points it was fitted to (a pose line: its newest n_p)"
    )


class SimTick(_Msg):
    """Simulator lockstep clock: the world has been stepped to ``tick``."""

    tick: Int64 = Field(ge=0)


class SimTruth(_Msg):
    """Ground truth from the simulator, for tests, audits and plots."""

    hand_force_n: Vec3 = Field(description="true hand force on the MTM handle, MTM base [N]")
    contact_force_n: Vec3 = Field(description="true tissue force on the tool, PSM base [N]")
    phantom_position_m: Position3
    psm_tip_m: Position3
    mtm_handle_m: Position3


M = TypeVar("M", bound=_Msg)


def vec3(a: object) -> tuple[float, float, float]:
    """A (3,) array as the wire's 3-tuple of floats."""
    x: Any = a
    return (float(x[0]), float(x[1]), float(x[2]))


def mat3(a: object) -> tuple[float, float, float, float, float, float, float, float, float]:
    """A (3, 3) array as the wire's row-major 9-tuple of floats."""
    import numpy as np

    f = np.asarray(a, dtype=np.float64).reshape(9)
    return (
        float(f[0]),
        float(f[1]),
        float(f[2]),
        float(f[3]),
        float(f[4]),
        float(f[5]),
        float(f[6]),
        float(f[7]),
        float(f[8]),
    )


# Messages this process encoded, decoded from memory in the in-process system (frozen
# models: safe to share between services; see hal.crtk.recent).
_ENCODED: recent.Recent[_Msg] = recent.Recent()


def encode(msg: _Msg) -> bytes:
    """The wire bytes of ``msg`` (compact JSON)."""
    payload = msg.__pydantic_serializer__.to_json(msg)
    if recent.active():
        _ENCODED.remember(payload, msg)
    return payload


def decode(model: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Parse and validate ``payload`` as ``model``; raise :class:`MessageError` if it is not one."""
    known = _ENCODED.recall(payload)
    if type(known) is model:
        return known
    try:
        return model.model_validate_json(bytes(payload))
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"]) or "<root>"
        raise MessageError(f"{model.__name__}: {loc}: {first['msg']}") from None


ALL_MESSAGES: tuple[type[_Msg], ...] = (
    MasterState,
    FixtureCommandMsg,
    TrocarState,
    SlaveState,
    ModeCommand,
    TareCommand,
    VFState,
    FixtureGeometry,
    SimTick,
    SimTruth,
)
