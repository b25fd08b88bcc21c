"""VF engine service: the core at 200 Hz, paced by the master's 1 kHz state.

Master state, slave state, trocar state, mode and coag pedal in → fixture command, engine
state and (on each new fit) the fixture geometry out. A stale slave state gives a zero
command (no force from a stale teleoperation map); a stale trocar state means no contact.
"""

from __future__ import annotations

import functools
import logging
import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hal.crtk.codec import decode_pedal, pedal_pressed
from pvf.input_health import InputHealth
from pvf.messages import (
    MAX_ERROR_CHARS,
    MAX_POSITION_M,
    FixtureCommandMsg,
    FixtureGeometry,
    MasterState,
    ModeCommand,
    SlaveState,
    TrocarState,
    VFState,
    decode,
    encode,
    mat3,
    vec3,
)
from pvf.node import (
    Node,
    crtk_stamp_s,
    event_window,
    is_fresh,
    msg_stamp_s,
)
from pvf.stamp_gate import STATE_MAX_LEAD_S, Admission, stream_gate
from pvf.state_pacer import StatePacer
from services.config_types import IDENTITY_ROW_MAJOR, Position3, RotationRowMajor
from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.curve import Curve
from services.vf_engine.errors import VFError
from services.vf_engine.fixture import Fixture
from services.vf_engine.io_types import EngineInputs, EngineOutput, Mode
from services.vf_engine.line import LineFixture
from services.vf_engine.port import PortReport
from services.vf_engine.state_on_clock import OnClock, state_stamp_s

SERVICE = "vf_engine"
_log = logging.getLogger("pvf.vf_engine")
# A pose line moves with its fit every tick: logged as it moves, at this period [s].
MOVED_FIXTURE_PERIOD_S = 0.5


class EngineNodeConfig(BaseModel):
    """VF engine service parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    engine: EngineConfig = EngineConfig()
    initial_mode: Mode = Mode.OFF
    initial_line_origin_m: Position3 | None = Field(
        None, description="pose mode's predefined line centre, slave frame [m]"
    )
    initial_line_rotation: RotationRowMajor = IDENTITY_ROW_MAJOR
    input_timeout_s: float = Field(0.03, gt=0.0, le=1.0, description="slave/trocar watchdog")
    geometry_samples: int = Field(100, ge=2, le=2000, description="points sent per fixture")
    restarted: bool = Field(
        False,
        description="replaces an engine that ran (set by `pvf vf` from $PVF_RESTARTS): "
        "with no tank kept by the master, start at ε, not full",
    )


def fixture_points(core: VFEngineCore, fx: Fixture) -> np.ndarray:
    """The points (N, 3) [m], slave frame, published with ``fx``: a curve's own (kept)
    points, for the newest drawing may be another's (a tap after a release, the fitted
    curve resuming, had published it with none: review finding); a line's, those of the
    pose fit it tracks."""
    if isinstance(fx.geometry, Curve):
        return fx.geometry.points
    return core.life.pose_points.points(last=core.config.pose_points)


def _initial_line(cfg: EngineNodeConfig) -> LineFixture | None:
    if cfg.initial_line_origin_m is None:
        return None
    R = np.array(cfg.initial_line_rotation).reshape(3, 3)
    return LineFixture(np.array(cfg.initial_line_origin_m), R, cfg.engine.line_length_m)


class EngineService:
    """The VF engine's loop body on an open node: :meth:`step` serves one VF tick.

    Args:
        node: The service's node (inboxes and publishers are declared on it here).
        config: Service parameters.
        lockstep: Wait for this tick's slave and trocar states (deterministic runs).
        wait_s: Lockstep: how long to wait for them, in [s].
    """

    NAME = SERVICE

    def __init__(
        self,
        node: Node,
        config: EngineNodeConfig | None = None,
        lockstep: bool = False,
        wait_s: float = 2.0,
    ) -> None:
        self.node = node
        keys = node.keys
        self.cfg = cfg = config or EngineNodeConfig()
        self.core = VFEngineCore(cfg.engine, _initial_line(cfg), restarted=cfg.restarted)
        self.lockstep = lockstep
        self.events = event_window(lockstep)
        self.wait_s = wait_s
        self.master_in = node.inbox(
            keys.pvf.master_state, lambda b: decode(MasterState, b), msg_stamp_s
        )
        self.slave_in = node.inbox(keys.pvf.slave_state, decode_slave_state, msg_stamp_s)
        self.trocar_in = node.inbox(
            keys.pvf.trocar_state, lambda b: decode(TrocarState, b), msg_stamp_s
        )
        self.mode_in = node.inbox(keys.pvf.mode, lambda b: decode(ModeCommand, b))
        self.coag_in = node.inbox(keys.footpedals.coag, decode_pedal, crtk_stamp_s, fifo=True)
        self.cmd_pub = node.control_publisher(keys.pvf.vf_command, lockstep)
        self.state_pub = node.data_publisher(keys.pvf.vf_state)
        self.pacer = StatePacer(lockstep)
        self.geom_pub = node.data_publisher(keys.pvf.vf_fixture)
        self.mode = cfg.initial_mode
        self.seq = 0
        self.gate = stream_gate(STATE_MAX_LEAD_S)  # the master states' stamps, as served
        self._published: Fixture | None = None  # the fixture object last published
        self.slave_clock: OnClock[SlaveState] = OnClock(cfg.input_timeout_s)
        self.trocar_clock: OnClock[TrocarState] = OnClock(cfg.input_timeout_s)
        self._t_published, self._geom_seq = -math.inf, 0

    def step(self, wait_s: float) -> bool:
        """Serve the next master state, waiting up to ``wait_s`` [s] for one; return
        whether a VF tick was served (every STATE_PERIOD_TICKS master ticks)."""
        gate = self.gate
        ms = self.master_in.wait_next(gate, wait_s)
        if ms is None:
            return False
        t_prev = gate.last_s
        admission = gate.admit(ms.t_s)
        if admission is Admission.HOLD:
            return False  # stamped far ahead: served only if the next state follows it
        if admission is Admission.SERVE_AFTER_OUTLIER:
            self.master_in.reject(gate.outlier_reason)
        elif admission is Admission.RESTART:
            self.core.restart_clock(ms.t_s - t_prev)
        if not self.pacer.due(ms.t_s):
            return False
        if self.lockstep:
            self.slave_in.wait_stamp(ms.t_s, self.wait_s)
            self.trocar_in.wait_stamp(ms.t_s, self.wait_s)
        sl = self.slave_clock.pick(self.slave_in, self.slave_in.poll(), ms.t_s)
        tr = self.trocar_clock.pick(self.trocar_in, self.trocar_in.poll(), ms.t_s)
        m = self.mode_in.poll()
        if m is not None:
            self.mode = Mode(m.mode)
        coag = pedal_pressed(self.coag_in.poll_through(ms.t_s, *self.events))
        out = self.core.step(_inputs(ms, sl, tr, self.mode, coag, self.cfg))
        self.cmd_pub.put(encode(_command_msg(out, self.seq)))
        self.state_pub.put(encode(_state_msg(out, self.seq, self.node.input_health())))
        self._publish_new_fixture(ms.t_s)
        self.seq += 1
        return True

    @property
    def clock_restarts(self) -> int:
        """How often the master's stamps went back (a restarted clock, :mod:`pvf.stamp_gate`)."""
        return self.gate.restarts

    def _publish_new_fixture(self, t_s: float) -> None:
        """Publish the fixture when a new one is rendered; a pose line also as it tracks
        its fit (the same version, moved), at most every :data:`MOVED_FIXTURE_PERIOD_S`."""
        core = self.core
        fx = core.fixture
        if fx is None or fx is self._published:
            return
        last = self._published
        moved = last is not None and fx.version == last.version  # the same line, tracked
        if moved and t_s - self._t_published < MOVED_FIXTURE_PERIOD_S:
            return
        self._published, self._t_published = fx, t_s
        s = np.linspace(0.0, 1.0, self.cfg.geometry_samples)
        samples = [np.asarray(fx.geometry.position(u)).reshape(3) for u in s]
        pts = fixture_points(core, fx)
        if not (_on_the_wire(samples) and _on_the_wire(pts)):
            # Telemetry only, and never a reason to stop: a line fitted to tips near the
            # wire's bound reached past it, and building the message stopped the engine
            # (review finding). The fixture is then not shown; it renders as it may.
            _log.warning("fixture %d reaches beyond ±%g m: not published", fx.version,
                         MAX_POSITION_M)  # fmt: skip
            return
        self.geom_pub.put(
            encode(
                FixtureGeometry(
                    t_s=t_s,
                    seq=self._geom_seq,
                    version=fx.version,
                    kind=fx.kind.value,
                    samples_m=tuple(vec3(p) for p in samples),
                    points_m=tuple(vec3(p) for p in pts),
                )
            )
        )
        self._geom_seq += 1


def decode_slave_state(payload: bytes) -> SlaveState:
    """Parse a slave state and check that its map is one (a rotation, a positive scale):
    a sample that is not is rejected and counted, not fatal to the engine."""
    msg = decode(SlaveState, payload)
    try:
        teleop_map(msg)
    except VFError as exc:
        raise ValueError(f"SlaveState: {exc}") from None
    return msg


def teleop_map(sl: SlaveState) -> TeleopMap:
    """The master ↔ slave map a slave state carries (the same object while it stays the
    same map: it changes only at a clutch or a realignment)."""
    return _teleop_map(
        sl.scale, sl.rotation_slave_from_master, sl.master_anchor_m, sl.slave_anchor_m
    )


@functools.lru_cache(maxsize=4)
def _teleop_map(
    scale: float,
    rotation: tuple[float, ...],
    master_anchor_m: tuple[float, float, float],
    slave_anchor_m: tuple[float, float, float],
) -> TeleopMap:
    # Cached: the map was built (and its rotation checked) twice per VF tick, and its
    # floats (TeleopMap.floats) are taken once per map object.
    return TeleopMap(
        scale,
        np.array(rotation).reshape(3, 3),
        np.array(master_anchor_m),
        np.array(slave_anchor_m),
    )


def _inputs(
    ms: MasterState,
    sl: SlaveState | None,
    tr: TrocarState | None,
    mode: Mode,
    coag: bool,
    cfg: EngineNodeConfig,
) -> EngineInputs:
    t = ms.t_s
    slave_fresh = sl is not None and is_fresh(t, sl.t_s, cfg.input_timeout_s)
    # The trocar's values are as old as the raw sample they come from (sample_t_s).
    trocar_fresh = tr is not None and is_fresh(t, state_stamp_s(tr), cfg.input_timeout_s)
    if sl is not None:
        teleop = teleop_map(sl)
        tip = np.array(sl.tip_m)
    else:
        teleop, tip = TeleopMap(), np.zeros(3)
    force = np.array(tr.force_n) if tr is not None and trocar_fresh else np.zeros(3)
    report = PortReport(
        ms.ticks, np.array(ms.x_m), ms.spring_energy_j, ms.work_j, ms.dissipated_j, ms.meter_id
    )
    return EngineInputs(
        t_s=t,
        mode=mode,
        coag_pressed=coag,
        master=report,
        master_velocity_m_per_s=np.array(ms.xdot_m_per_s),
        slave_tip_m=tip,
        contact=bool(trocar_fresh and tr is not None and tr.contact),
        contact_force_n=force,
        teleop=teleop,
        inputs_fresh=slave_fresh and sl is not None and sl.teleop_state == "following",
        master_rendering=ms.command_fresh,
        master_cut_stiffness_n_per_m=(
            math.inf if ms.cut_stiffness_n_per_m is None else ms.cut_stiffness_n_per_m
        ),
        predecessor_tank_j=ms.engine_tank_j,
    )


def _command_msg(out: EngineOutput, seq: int) -> FixtureCommandMsg:
    c = out.command
    return FixtureCommandMsg(
        t_s=c.t_s,
        seq=seq,
        x_d_m=vec3(c.x_d_m),
        projector=mat3(c.projector),
        stiffness_n_per_m=c.stiffness_n_per_m,
        damping_n_s_per_m=c.damping_n_s_per_m,
        tank_energy_j=out.state.tank_committed_j,
    )


def _state_msg(out: EngineOutput, seq: int, inputs: InputHealth) -> VFState:
    s = out.state
    return VFState(
        t_s=s.t_s,
        seq=seq,
        mode=s.mode.value,
        phase=s.phase.value,
        fixture_version=s.fixture_version,
        beta_space=s.beta_space,
        beta_time=s.beta_time,
        k_desired_n_per_m=s.k_desired_n_per_m,
        k_n_per_m=s.k_n_per_m,
        stiffness_held=s.stiffness_held,
        motion_scale=s.motion_scale,
        tank_energy_j=s.tank_energy_j,
        tank_underflows=s.tank_underflows,
        n_points=s.n_points,
        # Telemetry beyond the wire's bounds (a fixture reaching past them) is left out.
        distance_m=s.distance_m if 0.0 <= s.distance_m <= 4.0 * MAX_POSITION_M else None,
        last_error=s.last_error[:MAX_ERROR_CHARS],
        fixture_origin_m=(
            vec3(s.fixture_origin_m)
            if s.fixture_origin_m is not None and _on_the_wire([s.fixture_origin_m])
            else None
        ),
        inputs_rejected=inputs.rejected,
        inputs_dropped=inputs.dropped,
        inputs_last_error=inputs.last_error,
    )


def _on_the_wire(points: object) -> bool:
    """Whether every coordinate of ``points`` (N, 3) is within ±MAX_POSITION_M [m]."""
    a = np.asarray(points, dtype=np.float64)
    return a.size == 0 or bool(np.all(np.abs(a) <= MAX_POSITION_M))
