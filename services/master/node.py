"""Master service: renders the fixture on the MTM at the rate of its measurements (1 kHz).

measured_js in → servo_jf out, plus the master state (with the port's running sums) for
the VF engine. In lockstep the master waits for the fixture command the engine computed
at the previous VF tick, so a run is deterministic; in real time it renders the newest
command, and the core's watchdog fades a stale one out.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hal.crtk.codec import (
    JointStateData,
    decode_operating_state,
    encode_joint_state,
)
from hal.models.description import ArmDescription, DescriptionError, load_arm
from hal.models.identified import load_identified
from pvf.arm_readiness import ArmReadiness
from pvf.messages import FixtureCommandMsg, MasterState, decode, encode, vec3
from pvf.node import (
    MEASURED_SPEED_LIMIT,
    STATE_PERIOD_TICKS,
    TICK_S,
    Node,
    crtk_stamp_s,
    event_window,
    joint_state_decoder,
    msg_stamp_s,
)
from pvf.stamp_gate import (
    JOINT_STATE_MAX_LEAD_S,
    STATE_MAX_LEAD_S,
    Admission,
    stream_gate,
)
from pvf.state_pacer import StatePacer
from services.master.core import MasterConfig, MasterCore, MasterTick
from services.vf_engine.io_types import FixtureCommand

SERVICE = "master"
_log = logging.getLogger("pvf.master")


def command_from_msg(msg: FixtureCommandMsg) -> FixtureCommand:
    """The core's command from its wire form."""
    return FixtureCommand(
        msg.t_s,
        np.array(msg.x_d_m),
        np.array(msg.projector).reshape(3, 3),
        msg.stiffness_n_per_m,
        msg.damping_n_s_per_m,
    )


def mtm_description(path: Path | None) -> ArmDescription:
    """The MTM model the master computes with: the built-in one, or the identified one at
    ``path`` (its own link inertias and joint friction only: :mod:`hal.models.identified`),
    its errors naming the ``arm_model`` field."""
    if path is None:
        return load_arm("mtm")
    try:
        return load_identified(path, "mtm")
    except DescriptionError as exc:
        raise DescriptionError(f"arm_model: {exc}") from None


COMMAND_LATENCY_TICKS = 2  # lockstep: the engine's command at VF tick j applies from j + 2


def decode_command(payload: bytes) -> FixtureCommandMsg:
    """Parse a fixture command and check its projector: symmetric, idempotent, with
    eigenvalues in [0, 1] (1e-6); anything else is no constrained-axes projector and
    would render a non-conservative force, so the sample is rejected and counted."""
    msg = decode(FixtureCommandMsg, payload)
    if not is_projector(msg.projector):
        raise ValueError("FixtureCommandMsg.projector is not a symmetric idempotent projector")
    return msg


def is_projector(p: Sequence[float], atol: float = 1e-6, rtol: float = 1e-5) -> bool:
    """Whether the row-major 3×3 ``p`` (9,) is symmetric and idempotent as
    ``np.allclose(P, Pᵀ, rtol, atol) and np.allclose(P P, P, rtol, atol)`` says (False
    for NaN). Plain floats: through numpy this cost ~10 µs, for each command at 200 Hz."""
    for i in range(3):
        r0, r1, r2 = p[3 * i], p[3 * i + 1], p[3 * i + 2]
        for j in range(3):
            pij = p[3 * i + j]
            pji = p[3 * j + i]
            pp_ij = r0 * p[j] + r1 * p[3 + j] + r2 * p[6 + j]
            if not (
                abs(pji - pij) <= atol + rtol * abs(pij)
                and abs(pp_ij - pij) <= atol + rtol * abs(pij)
            ):
                return False
    return True


def required_command_tick(tick: int) -> int:
    """Lockstep: the VF tick whose command the master must use at master ``tick``.

    Two ticks of latency give the engine a whole tick to compute while the world steps,
    so the 200 Hz loop is off the 1 kHz critical path; the schedule is fixed, so a
    lockstep run stays deterministic.
    """
    return STATE_PERIOD_TICKS * ((tick - COMMAND_LATENCY_TICKS) // STATE_PERIOD_TICKS)


class MasterService:
    """The master's loop body on an open node: :meth:`step` serves one tick.

    Args:
        node: The service's node (inboxes and publishers are declared on it here).
        config: Core parameters.
        lockstep: Wait for each tick's scheduled fixture command (deterministic runs).
        wait_s: Lockstep: how long to wait for that command, in [s].
    """

    NAME = SERVICE

    def __init__(
        self,
        node: Node,
        config: MasterConfig | None = None,
        lockstep: bool = False,
        wait_s: float = 2.0,
    ) -> None:
        self.node = node
        keys = node.keys
        config = config or MasterConfig()
        self.desc = desc = mtm_description(config.arm_model)
        self.core = MasterCore(desc, config)
        self.lockstep = lockstep
        self.wait_s = wait_s
        self.js_in = node.inbox(
            keys.mtm.measured_js,
            # The master computes with q̇ (dynamics, observer): absurd speeds are faults.
            joint_state_decoder(desc.n_joints, desc, MEASURED_SPEED_LIMIT),
            crtk_stamp_s,
        )
        # Lockstep: in order, so that each tick gets exactly its scheduled command even
        # when the engine has already sent the next one.
        self.cmd_in = node.inbox(keys.pvf.vf_command, decode_command, msg_stamp_s, fifo=lockstep)
        # The arm's operating state (events, by stamp): the MTM is commanded only while it
        # is ENABLED, homed and not busy; homing, its torque is its own controller's.
        self.events = event_window(lockstep)
        state_in = node.inbox(
            keys.mtm.operating_state, decode_operating_state, crtk_stamp_s, fifo=True
        )
        self.readiness = ArmReadiness(state_in, self.events, config.require_arm_ready, "MTM", _log)
        self.jf_pub = node.control_publisher(keys.mtm.servo_jf, lockstep)
        self.state_pub = node.control_publisher(keys.pvf.master_state, lockstep)
        self.pacer = StatePacer(lockstep)
        self.names = tuple(desc.joint_names)  # one tuple: the encoder's fast path
        self.seq = 0
        self.gate = stream_gate(JOINT_STATE_MAX_LEAD_S)  # the MTM's stamps, as served
        self.cmd: FixtureCommand | None = None
        self._share_min = 1.0  # least fixture share since the last state (1 kHz → 200 Hz)
        self._cut_k_min = math.inf  # least stiffness rendered on a cut tick since then
        # The engine's tank as of its last command: kept here, where it outlives an engine
        # restart, so that a new engine does not start with a full tank again.
        self._engine_tank_j: float | None = None
        self.cmd_seq = -1
        self._t_first: float | None = None  # this master's first tick (per clock) [s]
        self._served: JointStateData | None = None  # the MTM sample last served

    def step(self, wait_s: float) -> bool:
        """Serve the next MTM joint state, waiting up to ``wait_s`` [s] for one; return
        whether a tick was served."""
        js: JointStateData | None = self.js_in.wait_next(self.gate, wait_s)
        if js is None:
            return False
        t = crtk_stamp_s(js)
        admission = self.gate.admit(t)
        if admission is Admission.HOLD:
            return False  # stamped far ahead: served only if the next sample follows it
        self._served = js
        if admission is Admission.SERVE_AFTER_OUTLIER:
            self.js_in.reject(self.gate.outlier_reason)
        elif admission is Admission.RESTART:
            self.core.restart_clock()
            # The commands of the old clock (one kept, more queued in lockstep) would
            # satisfy every wait for a stamp on the new one.
            self.cmd_in.clear()
            self.cmd, self.cmd_seq = None, -1
            self._t_first = None
        if self._t_first is None:
            self._t_first = t
        tick = round(t / TICK_S)
        need_t = required_command_tick(tick) * TICK_S - 0.5 * TICK_S
        if not self.lockstep:
            msg = self.cmd_in.poll()
        elif tick < COMMAND_LATENCY_TICKS:
            msg = None  # no command is scheduled yet
        elif need_t < self._t_first - 0.5 * TICK_S:
            # A command scheduled for before this master's first tick was computed from
            # a predecessor's report (a restart), and the core renders nothing of that
            # time. Waiting for it deadlocked a restarted master with the engine, which
            # waits for this master's state first.
            msg = self.cmd_in.poll()
        else:
            msg = self._scheduled_command(need_t)
        if msg is not None and msg.seq != self.cmd_seq:
            refused = self._refusal(msg, t)
            if refused:
                self.cmd_seq = msg.seq  # counted once per command
                self.cmd_in.reject(refused)
            else:
                self.cmd, self.cmd_seq = command_from_msg(msg), msg.seq
                self._engine_tank_j = msg.tank_energy_j
        q, qd = np.asarray(js.position), np.asarray(js.velocity)
        if self.readiness.update(t):
            out = self.core.step(t, q, qd, self.cmd)
            # Within the joints' limits already: the core saturates, so that the fixture
            # force it reports (and the tank accounts) is the one this torque renders.
            self.jf_pub.put(encode_joint_state(js.stamp_ns, self.names, [], [], out.tau))
        else:
            # Nothing sent: the arm does what its own controller says (a torque sent to a
            # homing MTM would fight its homing), and no fixture is metered or kept.
            out = self.core.release(t, q, qd)
        # A cut on any tick, not only on the state ticks, must reach the engine.
        self._share_min = min(self._share_min, out.fixture_share)
        self._cut_k_min = min(self._cut_k_min, out.cut_stiffness_n_per_m)
        if self.pacer.due(t):
            self._publish_state(t, out)
            self._share_min, self._cut_k_min = 1.0, math.inf
        return True

    @property
    def arm_ready(self) -> bool:
        """Whether the arm took commands at the last tick (its operating state)."""
        return self.readiness.ready

    def _refusal(self, msg: FixtureCommandMsg, t: float) -> str:
        """Why the command ``msg`` may not become the one in hand at tick ``t`` [s], or "".

        One computed before the one in hand and delivered after it: taken, it rendered a
        stiffness the engine had already withdrawn (review finding: 500 N/m back on the
        hand during a clutch; one 0.6 s old, with its old tank, made the engine fade in
        again); a clock restart clears the one in hand (:meth:`step`). One stamped ahead
        of this tick by more than the command timeout answers no report of this clock
        (another clock's, a glitch): taken, it made every later command look older, and
        refused, for as long as its lead (review finding: the fixture off for 100 s)."""
        lead = msg.t_s - t
        if lead > self.core.config.command_timeout_s:
            return f"fixture command seq {msg.seq} stamped {lead:.6f} s ahead of this tick"
        held = self.cmd
        if held is not None and not msg.t_s > held.t_s:  # (a restarted clock cleared it)
            return (
                f"fixture command seq {msg.seq} stamped {msg.t_s:.6f} s is not newer than "
                f"the one in hand ({held.t_s:.6f} s)"
            )
        return ""

    def _scheduled_command(self, need_t: float) -> FixtureCommandMsg | None:
        """Lockstep: the command stamped at or after ``need_t`` [s], in order, up to a few
        VF periods later; one stamped further ahead, computed from no report of this
        clock yet, is passed over and counted (taken, it froze the commands for its
        lead and the fixture faded out: fault campaign finding)."""
        return self.cmd_in.wait_window(need_t, need_t + STATE_MAX_LEAD_S, self.wait_s)

    @property
    def clock_restarts(self) -> int:
        """How often the MTM's stamps went back (a restarted clock, :mod:`pvf.stamp_gate`)."""
        return self.gate.restarts

    def on_stop(self) -> None:
        """Leave the MTM with gravity compensation only, as the dVRK does when its teleop
        stops: the arm holds its last effort until its watchdog (30 ms), and a last torque
        with the fixture in it would give the hand energy no meter accounts."""
        js = self._served  # not the inbox's newest: that may be a sample the gate holds
        if js is None or not self.arm_ready:  # (not ready: it was sent nothing, nor is now)
            return
        tau = self.core.gravity_torque(np.asarray(js.position))
        # Stamped just after the last command, so that the arm takes it as the newer one.
        self.jf_pub.put(encode_joint_state(js.stamp_ns + 1000, self.names, [], [], tau))

    def _publish_state(self, t: float, out: MasterTick) -> None:
        r, inputs = out.report, self.node.input_health()
        self.state_pub.put(
            encode(
                MasterState(
                    t_s=t,
                    seq=self.seq,
                    x_m=vec3(out.x_m),
                    xdot_m_per_s=vec3(out.xdot_m_per_s),
                    f_h_hat_n=vec3(out.f_h_hat_n),
                    f_vf_n=vec3(out.f_vf_n),
                    spring_energy_j=r.spring_energy_j,
                    damping_power_w=out.damping_power_w,
                    ticks=r.ticks,
                    work_j=r.work_j,
                    dissipated_j=r.dissipated_j,
                    stiffness_n_per_m=out.stiffness_n_per_m,
                    dt_s=TICK_S,
                    command_seq=self.cmd_seq,
                    command_fresh=out.command_fresh,
                    meter_id=r.meter_id,
                    fixture_share=self._share_min,
                    cut_stiffness_n_per_m=None if self._cut_k_min == math.inf else self._cut_k_min,
                    arm_ready=self.arm_ready,
                    engine_tank_j=self._engine_tank_j,
                    inputs_rejected=inputs.rejected,
                    inputs_dropped=inputs.dropped,
                    inputs_last_error=inputs.last_error,
                )
            )
        )
        self.seq += 1
