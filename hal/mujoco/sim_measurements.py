"""What the simulator publishes at each tick k, on the CRTK keys and the project's own.

In this order, stamped t_k: pedal and presence changes and the arms' operating states
(on change, and repeated); measured_js of both arms; their
measured_cp every ``slow_every`` ticks; the trocar wrench; the ground truth every
``truth_every`` ticks; ``pvf/sim/tick`` every ``slow_every`` ticks. Pedal events go
first: a service woken by tick k's joint states (or by anything computed from them) has
then already been handed tick k's pedal states, so a lockstep run does not depend on
thread timing.
"""

from __future__ import annotations

import numpy as np
import zenoh

from hal.crtk import codec
from hal.interfaces import PEDAL_BUTTON, OperatingState, PedalState
from hal.mujoco.runner import SimRunner
from pvf.keys import Keys
from pvf.messages import SimTick, SimTruth, encode, vec3
from pvf.node import Node

PRESENCE_REPEAT_TICKS = 200  # 5 Hz
_ZERO3 = np.zeros(3)  # the trocar sensor measures no torque
_ZERO3.flags.writeable = False


class Measurements:
    """The simulator's publishers and the pedal states last sent."""

    def __init__(
        self, node: Node, keys: Keys, lockstep: bool, *, truth_every: int, slow_every: int
    ):
        k = keys
        self.truth_every = truth_every
        self.slow_every = slow_every  # PSM measured_cp and the sim tick: nobody needs 1 kHz
        self.pub: dict[str, zenoh.Publisher] = {
            name: node.control_publisher(key, lockstep)
            for name, key in {
                "mtm_js": k.mtm.measured_js,
                "mtm_cp": k.mtm.measured_cp,
                "psm_js": k.psm.measured_js,
                "psm_cp": k.psm.measured_cp,
                "trocar": k.trocar.measured_cf,
                "tick": k.pvf.sim_tick,
            }.items()
        }
        for name, key in {
            "coag": k.footpedals.coag,
            "clutch": k.footpedals.clutch,
            "present": k.footpedals.operator_present,
            "psm_state": k.psm.operating_state,
            "mtm_state": k.mtm.operating_state,
        }.items():
            self.pub[name] = node.event_publisher(key, lockstep)
        self._truth_pub = node.data_publisher(k.pvf.sim_truth)
        self._pedals: dict[str, PedalState] = {}
        self._arm_states: dict[str, OperatingState] = {}
        self._seq = 0

    def publish(self, runner: SimRunner, tick: int, stamp_ns: int) -> None:
        """Everything of the ``tick``-th tick served, stamped ``stamp_ns`` [ns]."""
        p = self.pub
        self._publish_pedals(runner, tick, stamp_ns)
        slow = tick % self.slow_every == 0
        for arm, js_key, cp_key in (
            (runner.mtm, "mtm_js", "mtm_cp"),
            (runner.psm, "psm_js", "psm_cp"),
        ):
            js = arm.measured_js()
            p[js_key].put(
                codec.encode_joint_state(
                    stamp_ns, arm.joint_names, js.position, js.velocity, js.effort
                )
            )
            if slow:  # measured_cp: nobody here needs 1 kHz
                cp = arm.measured_cp()
                p[cp_key].put(
                    codec.encode_pose(stamp_ns, cp.position_m, cp.rotation, frame_id=arm.name)
                )
        _, force = runner.force_sensor.measured_cf()
        p["trocar"].put(codec.encode_wrench(stamp_ns, force, _ZERO3, frame_id="PSM1"))
        if tick % self.truth_every == 0:
            self._publish_truth(runner)
        if slow:
            p["tick"].put(encode(SimTick(t_s=runner.time_s, seq=self._seq, tick=runner.world.tick)))
            self._seq += 1

    def _publish_pedals(self, runner: SimRunner, tick: int, stamp_ns: int) -> None:
        pedals = runner.pedals
        for name, state in (
            ("coag", pedals.coag()),
            ("clutch", pedals.clutch()),
            ("present", PedalState.PRESSED if pedals.operator_present() else PedalState.RELEASED),
        ):
            # Pedals are events, as the dVRK console sends them; presence is also repeated
            # (every PRESENCE_REPEAT_TICKS) so that a restarted slave, which treats an
            # unheard presence as absent, can engage again.
            repeat = name == "present" and tick % PRESENCE_REPEAT_TICKS == 0
            if self._pedals.get(name) != state or repeat:
                self._pedals[name] = state
                self.pub[name].put(codec.encode_joy(stamp_ns, [PEDAL_BUTTON[state]]))
        # The arms' operating states, on change as the dVRK publishes them (the slave and
        # the robot-side watchdog read them), and repeated as presence is.
        for name, arm in (("psm_state", runner.psm), ("mtm_state", runner.mtm)):
            arm_state = arm.operating_state()
            if arm_state != self._arm_states.get(name) or tick % PRESENCE_REPEAT_TICKS == 0:
                self._arm_states[name] = arm_state
                self.pub[name].put(
                    codec.encode_operating_state(stamp_ns, arm_state.value, True, False)
                )

    def _publish_truth(self, runner: SimRunner) -> None:
        tr = runner.truth()
        self._truth_pub.put(
            encode(
                SimTruth(
                    t_s=tr.t_s,
                    seq=tr.tick,
                    hand_force_n=vec3(tr.hand_force_n),
                    contact_force_n=vec3(tr.contact_force_n),
                    phantom_position_m=vec3(tr.phantom_pose[:3, 3]),
                    psm_tip_m=vec3(tr.psm_tool_pose[:3, 3]),
                    mtm_handle_m=vec3(tr.mtm_tool_pose[:3, 3]),
                )
            )
        )
