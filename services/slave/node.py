"""Slave service: dVRK-style teleoperation of the PSM (scale, clutch, alignment, IK).

MTM and PSM measured_js in → PSM servo_jp out, plus the slave state (tool tip
and the master ↔ slave map) for the VF engine. If the MTM pose goes stale, the operator
leaves, or the clutch is pressed, the PSM holds its last commanded joints.
"""

from __future__ import annotations

import logging

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hal.crtk.codec import (
    JointStateData,
    decode_operating_state,
    decode_pedal,
    encode_joint_state,
    pedal_pressed,
    pedal_tapped,
)
from hal.crtk.data import JoyData
from hal.models.description import load_arm
from pvf.arm_readiness import ArmReadiness
from pvf.messages import SlaveState, encode, mat3, vec3
from pvf.node import (
    TICK_S,
    Node,
    crtk_stamp_s,
    event_window,
    is_fresh,
    joint_state_decoder,
)
from pvf.stamp_gate import JOINT_STATE_MAX_LEAD_S, Admission, stream_gate
from pvf.state_pacer import StatePacer
from services.config_types import IDENTITY_ROW_MAJOR, JointSpeedLimit, RotationRowMajor
from services.slave.ik import PsmIK, ToolFK
from services.slave.teleop import TeleopConfig, TeleopCore, TeleopOutput, TeleopState
from services.slave.teleop_map import TeleopMap

SERVICE = "slave"
_log = logging.getLogger("pvf.slave")
# After the PSM stream's clock restarts, this many samples with nothing commanded before
# the slave commands where the arm is (5 ms at 1 kHz: within the arm's 30 ms watchdog);
# a replay of fewer old samples than this cannot move the PSM.
SETTLE_SAMPLES = 5


class SlaveConfig(BaseModel):
    """Slave service parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    teleop: TeleopConfig = TeleopConfig(relative_orientation=True)
    rotation_slave_from_master: RotationRowMajor = Field(
        IDENTITY_ROW_MAJOR,
        description="R_sm row-major: MTM-base directions into PSM-base directions",
    )
    master_timeout_s: float = Field(0.03, gt=0.0, le=1.0, description="MTM pose watchdog [s]")
    max_joint_speed: tuple[JointSpeedLimit, ...] = Field(
        (2.0, 2.0, 0.3, 4.0, 4.0, 4.0),
        min_length=6,
        max_length=6,
        description="per PSM joint, in (0, 20] [rad/s], [m/s]",
    )
    require_arm_ready: bool = Field(
        True,
        description="command the PSM only while its operating_state says ENABLED, homed "
        "and not busy, and follow the MTM only while its own says so, once one is heard "
        "(before: as ready; False: ignore both)",
    )
    restarted: bool = Field(
        False,
        description="replaces a slave that ran (set by `pvf slave` from $PVF_RESTARTS): the "
        "clutch may be held, and pedals are events, so the PSM holds as if clutched until "
        "a clutch event is heard",
    )


class SlaveService:
    """The slave's loop body on an open node: :meth:`step` serves one PSM tick.

    Args:
        node: The service's node (inboxes and publishers are declared on it here).
        config: Service parameters.
        lockstep: Take every PSM and MTM sample in order (deterministic runs).
        wait_s: Lockstep: how long to wait for this tick's MTM joints, in [s].
    """

    NAME = SERVICE

    def __init__(
        self,
        node: Node,
        config: SlaveConfig | None = None,
        lockstep: bool = False,
        wait_s: float = 2.0,
    ) -> None:
        self.node = node
        keys = node.keys
        self.cfg = cfg = config or SlaveConfig()
        desc = load_arm("psm")
        self.ik = PsmIK(desc, max_joint_speed=np.array(cfg.max_joint_speed))
        mtm_desc = load_arm("mtm")
        self.mtm_fk = ToolFK(mtm_desc)
        self.R_sm = np.array(cfg.rotation_slave_from_master).reshape(3, 3)
        self.teleop = TeleopCore(config=cfg.teleop, rotation_slave_from_master=self.R_sm)
        # The dVRK console's joint names on the command, as the real PSM's own stream
        # carries them (one tuple: the encoder's fast path).
        self.names = tuple(desc.console_joint_names or desc.joint_names)
        self.lockstep = lockstep
        self.wait_s = wait_s
        self.events = event_window(lockstep)
        # Lockstep: the simulator lets the slave lag a tick (its setpoint is applied one
        # tick later), so it must see every sample in order to stay deterministic.
        self.psm_in = node.inbox(
            keys.psm.measured_js,
            joint_state_decoder(desc.n_joints, desc),
            crtk_stamp_s,
            fifo=lockstep,
        )
        # The MTM pose from its joints (FK on the same description) rather than from
        # measured_cp: one stream fewer at 1 kHz, and the same numbers.
        self.mtm_in = node.inbox(
            keys.mtm.measured_js,
            joint_state_decoder(mtm_desc.n_joints, mtm_desc),
            crtk_stamp_s,
            fifo=lockstep,
        )
        # Pedal events in order, by stamp: in lockstep each is taken at the tick its stamp
        # falls in (the simulator may already have sent the next ticks' events).
        self.clutch_in = node.inbox(keys.footpedals.clutch, decode_pedal, crtk_stamp_s, fifo=True)
        self.present_in = node.inbox(
            keys.footpedals.operator_present, decode_pedal, crtk_stamp_s, fifo=True
        )
        # The arm's operating state (an event stream, as the pedals): commands only
        # while it is ENABLED, homed and not busy. Streamed regardless, the hold setpoint
        # stepped an arm moved meanwhile (homing, its own clutch button) back to it the
        # moment it took commands again (review finding).
        state_in = node.inbox(
            keys.psm.operating_state, decode_operating_state, crtk_stamp_s, fifo=True
        )
        self.readiness = ArmReadiness(
            state_in, self.events, self.cfg.require_arm_ready, "PSM", _log
        )
        # The MTM's too, as the dVRK's PSM teleoperation requires of both arms: an MTM
        # homing, disabled or moving on its own is no surgeon's hand to follow (review
        # finding: the PSM followed an MTM homing by itself). Not ready, it is no fresh
        # source: the teleop disables and anchors afresh once it is ready again.
        mtm_state_in = node.inbox(
            keys.mtm.operating_state, decode_operating_state, crtk_stamp_s, fifo=True
        )
        self.mtm_readiness = ArmReadiness(
            mtm_state_in, self.events, self.cfg.require_arm_ready, "MTM", _log
        )
        self.jp_pub = node.control_publisher(keys.psm.servo_jp, lockstep)
        self.state_pub = node.control_publisher(keys.pvf.slave_state, lockstep)
        self.pacer = StatePacer(lockstep)
        self.seq = 0
        self.gate = stream_gate(JOINT_STATE_MAX_LEAD_S)  # the PSM's stamps, as served
        self.q_hold: np.ndarray | None = None
        self._settling = 0  # samples still to keep the course before commanding again
        self._clutch_seen: JoyData | None = None  # the clutch event in force at the last tick

    def step(self, wait_s: float) -> bool:
        """Serve the next PSM joint state, waiting up to ``wait_s`` [s] for one; return
        whether a tick was served."""
        gate = self.gate
        js = self.psm_in.wait_next(gate, wait_s)
        if js is None:
            return False
        cfg, ik = self.cfg, self.ik
        t_prev, t = gate.last_s, crtk_stamp_s(js)
        admission = gate.admit(t)
        if admission is Admission.HOLD:
            return False  # stamped far ahead: served only if the next sample follows it
        if admission is Admission.SERVE_AFTER_OUTLIER:
            self.psm_in.reject(gate.outlier_reason)
        if admission is Admission.RESTART:
            # A restarted clock may be a reset world, the arms elsewhere, and a pair of
            # old samples replayed looks like one. Set at once to the measured joints, a
            # replayed pair stepped the command 78 times the rate limit; kept, or walked
            # there, the old command pulled a reset arm back (its PID chasing the command:
            # 10 rad/s); followed on, the old anchors moved the PSM by the MTM's
            # displacement (review findings). So the slave
            # sends nothing (the arm holds where it is) for SETTLE_SAMPLES samples, then
            # commands where the arm then is, the teleop off meanwhile; it anchors and
            # aligns again. After a replay the stream's own samples come back within
            # them (held, then a jump), so the arm is read from those. A jump alone (a
            # gap in the stream) changes nothing here: the command is the slave's own.
            # (The old clock's MTM samples are passed over by _mtm_sample.)
            self._settling = SETTLE_SAMPLES
        if not self.readiness.update(t):
            # Nothing commanded (the arm does what its own controller says), the teleop
            # off; when the arm is ready again, it settles and anchors afresh as after a
            # restart, from where the arm then is.
            self._settling = max(self._settling, SETTLE_SAMPLES)
            self.q_hold = None
        # The rate limits hold per measured interval: a PSM publishing faster than 1 kHz
        # (the dVRK's IO runs at 1.5 kHz) gets shorter steps, and a gap in its stream is
        # no licence for a longer one than its period (nor a restarted clock for any).
        # The period is the stream's own, learnt: a dVRK publishing at 100 Hz (its
        # console's default period is 10 ms) had its PSM's rate limits cut tenfold, the
        # PSM lagging the hand (review finding).
        if t_prev < 0.0 or t < t_prev:
            dt = TICK_S
        else:
            step = t - t_prev  # (the period only when a step is longer: off the 1 kHz path)
            dt = step if step <= TICK_S else min(max(TICK_S, gate.period_s()), step)
        q = np.asarray(js.position)
        settling = self._settling > 0
        if settling:
            self._settling -= 1
        if self.q_hold is None or (settling and self._settling == 0):
            self.q_hold = q.copy()  # (a joint beyond its limit walks back: see PsmIK)
        mtm = self._mtm_sample(t)
        mtm_ready = self.mtm_readiness.update(t)  # (not ready: no hand to follow)
        # After a gap in the PSM's stream (a jump) the teleop disables for the tick and
        # anchors again: whatever happened meanwhile (a clutch cycle, presence lost and
        # regained) may not all have been heard (review finding: the PSM followed the
        # repositioning of a clutch cycle inside a 0.3 s gap).
        fresh = (
            not settling
            and mtm_ready
            and admission is not Admission.JUMP
            and mtm is not None
            and is_fresh(t, crtk_stamp_s(mtm), cfg.master_timeout_s)
        )
        # A press (or a loss of presence) taken in one tick with a later release counts
        # for this tick: the teleop then anchors again at the next (latched, see
        # Inbox.poll_through).
        clutch_joy = self.clutch_in.poll_through(t, *self.events, latch=_clutching)
        # A tap is a press and a release: clutched for the tick it comes, so that the
        # teleop anchors afresh at the next (read as a release, it never did).
        tapped = pedal_tapped(clutch_joy) and clutch_joy is not self._clutch_seen
        self._clutch_seen = clutch_joy
        # A restarted slave cannot know whether the surgeon holds the clutch (the dVRK
        # sends pedals only on change): following then could drag the PSM along while
        # the MTM is being repositioned, so it holds until it hears the pedal.
        clutch = pedal_pressed(clutch_joy) or tapped or (clutch_joy is None and cfg.restarted)
        present = pedal_pressed(self.present_in.poll_through(t, *self.events, latch=_absent))
        # Without this tick's MTM sample (a lockstep wait that timed out), the teleop still
        # sees the last one, not fresh: it disables, and re-anchors when the stream comes
        # back. Skipping the update kept it following, and the PSM then lurched by the
        # scaled motion of the MTM it had not seen.
        source = self.mtm_in.value  # (this tick's sample when it came: wait/poll set it)
        if source is None:
            out = None
        else:
            p_mtm, R_mtm = self.mtm_fk.forward(np.asarray(source.position))
            # The teleoperation anchors and aligns on the commanded pose (the dVRK's
            # setpoint_cp), not the measured one: under a tissue load the two differ, and
            # anchoring on the measured pose would step the command, at engage, by the
            # tracking error while the IK continues from the commanded joints.
            p_cmd, R_cmd = ik.forward(self.q_hold)
            out = self.teleop.update(
                p_mtm,
                R_mtm,
                p_cmd,
                R_cmd,
                clutch=clutch,
                # Teleoperation only while the operator is known to be present: a
                # presence never heard (e.g. after a restart) counts as absent.
                operator_present=present,
                master_fresh=fresh,
            )
        if (
            out is not None
            and out.target_position_m is not None
            and out.target_rotation is not None
        ):
            self.q_hold = ik.solve(self.q_hold, out.target_position_m, out.target_rotation, dt).q
        if self._settling == 0:
            self.jp_pub.put(encode_joint_state(js.stamp_ns, self.names, self.q_hold))
        if self.pacer.due(t):  # the measured tip, for telemetry only: at the state rate
            self._publish_state(t, out, ik.forward(q)[0])
        return True

    @property
    def arm_ready(self) -> bool:
        """Whether the arm took commands at the last tick (its operating state)."""
        return self.readiness.ready

    def _mtm_sample(self, t: float) -> JointStateData | None:
        """The MTM sample for the PSM sample stamped ``t`` [s]: in lockstep the one of the
        same tick (in order), in real time the newest."""
        if not self.lockstep:
            return self.mtm_in.poll()
        # One stamped ahead of the stream is passed over (counted): taken as the tick's
        # sample, it kept the teleop disabled until the clock caught up.
        return self.mtm_in.wait_window(t, t + JOINT_STATE_MAX_LEAD_S, self.wait_s)

    @property
    def clock_restarts(self) -> int:
        """How often the PSM's stamps went back (a restarted clock, :mod:`pvf.stamp_gate`)."""
        return self.gate.restarts

    def _publish_state(self, t: float, out: TeleopOutput | None, p_psm: np.ndarray) -> None:
        m = teleop_map_or_identity(out, p_psm, self.R_sm, self.cfg.teleop.scale)
        inputs = self.node.input_health()
        self.state_pub.put(
            encode(
                SlaveState(
                    t_s=t,
                    seq=self.seq,
                    teleop_state=(out.state if out is not None else TeleopState.DISABLED).value,
                    tip_m=vec3(p_psm),
                    scale=m.scale,
                    rotation_slave_from_master=mat3(m.rotation_slave_from_master),
                    master_anchor_m=vec3(m.master_anchor_m),
                    slave_anchor_m=vec3(m.slave_anchor_m),
                    arm_ready=self.arm_ready,
                    inputs_rejected=inputs.rejected,
                    inputs_dropped=inputs.dropped,
                    inputs_last_error=inputs.last_error,
                )
            )
        )
        self.seq += 1


def teleop_map_or_identity(
    out: TeleopOutput | None, p_psm: np.ndarray, R_sm: np.ndarray, scale: float
) -> TeleopMap:
    """The map in force, or a map anchored at the PSM before the first MTM sample."""
    if out is not None:
        return out.teleop_map
    return TeleopMap(scale, R_sm, np.zeros(3), p_psm)


def _absent(joy: JoyData) -> bool:
    return not pedal_pressed(joy)


def _clutching(joy: JoyData) -> bool:
    return pedal_pressed(joy) or pedal_tapped(joy)
