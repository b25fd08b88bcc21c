"""What type travels on which key: CRTK keys carry ROS 2 CDR, own keys carry JSON schemas.

Used by the recorder (to register MCAP schemas Foxglove and the mcap CLI understand) and by
tools that decode arbitrary topics.
"""

from __future__ import annotations

from dataclasses import dataclass

from hal.crtk import types as ros
from pvf import messages as m
from pvf.keys import Keys


@dataclass(frozen=True)
class TopicType:
    """The encoding of one key.

    Attributes:
        encoding: ``"cdr"`` (a ROS 2 message) or ``"json"`` (one of :mod:`pvf.messages`).
        type_name: ROS 2 type (``sensor_msgs/msg/JointState``) or the message class name.
        model: The pydantic class for JSON topics, else ``None``.
    """

    encoding: str
    type_name: str
    model: type[m._Msg] | None = None


def topic_types(keys: Keys) -> dict[str, TopicType]:
    """Every known data key under ``keys`` with its type."""

    def cdr(name: str) -> TopicType:
        return TopicType("cdr", name)

    def js(model: type[m._Msg]) -> TopicType:
        return TopicType("json", model.__name__, model)

    k, pv = keys, keys.pvf
    return {
        k.mtm.measured_js: cdr(ros.JOINT_STATE),
        k.mtm.measured_cp: cdr(ros.POSE_STAMPED),
        k.mtm.measured_cv: cdr(ros.TWIST_STAMPED),
        k.mtm.servo_jf: cdr(ros.JOINT_STATE),
        k.mtm.body_servo_cf: cdr(ros.WRENCH_STAMPED),
        k.mtm.operating_state: cdr(ros.OPERATING_STATE),
        k.mtm.hold: cdr(ros.EMPTY),
        k.psm.measured_js: cdr(ros.JOINT_STATE),
        k.psm.measured_cp: cdr(ros.POSE_STAMPED),
        k.psm.servo_jp: cdr(ros.JOINT_STATE),
        k.psm.servo_cp: cdr(ros.POSE_STAMPED),
        k.psm.operating_state: cdr(ros.OPERATING_STATE),
        k.psm.hold: cdr(ros.EMPTY),
        k.footpedals.coag: cdr(ros.JOY),
        k.footpedals.clutch: cdr(ros.JOY),
        k.footpedals.operator_present: cdr(ros.JOY),
        k.trocar.measured_cf: cdr(ros.WRENCH_STAMPED),
        pv.master_state: js(m.MasterState),
        pv.vf_command: js(m.FixtureCommandMsg),
        pv.vf_state: js(m.VFState),
        pv.vf_fixture: js(m.FixtureGeometry),
        pv.slave_state: js(m.SlaveState),
        pv.trocar_state: js(m.TrocarState),
        pv.mode: js(m.ModeCommand),
        pv.trocar_tare: js(m.TareCommand),
        pv.sim_tick: js(m.SimTick),
        pv.sim_truth: js(m.SimTruth),
    }
