"""The slave's pedal and operating-state events in real time, around gaps and stalls.

Review findings, each once reproduced against the service: after a gap in the PSM's
stream (or a stalled slave) a clutch press sent meanwhile was refused as a replay, a
clutch cycle inside it read as "released" with no new anchor, an arm that went busy and
ready again was commanded its old hold setpoint in one step, and a reordered old
"released" overrode a newer "pressed". Each time the PSM followed the MTM while it must
not. The service is fed by hand through a node without Zenoh (samples straight into its
inboxes), one 1 ms tick at a time; tolerances: 1e-9 m on the PSM tip, 1e-12 rad.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from hal.crtk import codec
from hal.models.description import load_arm
from pvf.channels import FifoChannel, LatestSample, ReceivedSample
from pvf.inbox import Inbox
from pvf.input_health import input_health
from pvf.keys import Keys
from services.slave.node import SlaveService

MS = 1_000_000  # [ns]
PSM, MTM = load_arm("psm"), load_arm("mtm")
Q_PSM = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])


def q_mtm(yaw_rad: float = 0.0) -> np.ndarray:
    """MTM joints (7,) with the outer yaw at ``yaw_rad`` (0.3 rad: ≈ 12 cm at the handle)."""
    return np.array([yaw_rad, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])


class _Publisher:
    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)


class _HandNode:
    """What SlaveService needs of a Node, with no session: inboxes fed by hand."""

    def __init__(self) -> None:
        self.keys = Keys(namespace="test_slave_events")
        self.boxes: dict[str, Inbox] = {}  # type: ignore[type-arg]
        self.pubs: dict[str, _Publisher] = {}

    def inbox(self, key, decoder, stamp_s=None, fifo=False):  # type: ignore[no-untyped-def]
        box = Inbox(key, decoder, stamp_s)
        box.channel = FifoChannel() if fifo else LatestSample()
        self.boxes[key] = box
        return box

    def control_publisher(self, key, lockstep=False):  # type: ignore[no-untyped-def]
        self.pubs[key] = _Publisher()
        return self.pubs[key]

    def input_health(self):  # type: ignore[no-untyped-def]
        return input_health(list(self.boxes.values()))

    def send(self, key: str, payload: bytes) -> None:
        self.boxes[key].channel.put(ReceivedSample(key, payload, None, time.monotonic_ns()))


class _Rig:
    """A real-time slave, following after 50 ticks (operator present, arm ready)."""

    def __init__(self) -> None:
        self.node = _HandNode()
        self.k = self.node.keys
        self.slave = SlaveService(self.node, lockstep=False, wait_s=0.0)  # type: ignore[arg-type]
        self.pedal("operator_present", 1, 1)
        self.state(1)
        for ms in range(1, 50):
            self.tick(ms)
        assert self.slave.teleop.state.value == "following"

    def pedal(self, which: str, ms: int, button: int) -> None:
        self.node.send(getattr(self.k.footpedals, which), codec.encode_joy(ms * MS, [button]))

    def state(self, ms: int, busy: bool = False) -> None:
        payload = codec.encode_operating_state(ms * MS, "ENABLED", True, busy)
        self.node.send(self.k.psm.operating_state, payload)

    def feed(self, ms: int, yaw_rad: float = 0.0, q_psm: np.ndarray | None = None) -> None:
        """MTM and PSM samples of tick ``ms`` (the PSM at its command unless given)."""
        held = self.slave.q_hold if self.slave.q_hold is not None else Q_PSM
        q = held if q_psm is None else q_psm
        self.node.send(
            self.k.mtm.measured_js,
            codec.encode_joint_state(ms * MS, MTM.joint_names, q_mtm(yaw_rad), [0.0] * 7),
        )
        self.node.send(
            self.k.psm.measured_js,
            codec.encode_joint_state(ms * MS, PSM.joint_names, q, [0.0] * 6),
        )

    def tick(self, ms: int, yaw_rad: float = 0.0, q_psm: np.ndarray | None = None) -> None:
        self.feed(ms, yaw_rad, q_psm)
        self.slave.step(0.0)

    def commands(self) -> list[np.ndarray]:
        pub = self.node.pubs[self.k.psm.servo_jp]
        return [np.asarray(codec.decode_joint_state(p).position) for p in pub.payloads]

    def tip_m(self) -> np.ndarray:
        return self.slave.ik.forward(self.commands()[-1])[0]


def test_a_clutch_pressed_during_a_gap_of_over_a_second_still_clutches() -> None:
    rig = _Rig()
    tip0 = rig.tip_m()
    rig.pedal("clutch", 60, 1)  # pressed and held; the PSM's stream is silent until 1.29 s
    for ms in range(1290, 1400):
        rig.tick(ms, yaw_rad=0.3 * min(1.0, max(0.0, (ms - 1300) / 100)))  # repositioning
    assert rig.slave.clutch_in.rejected == 0
    assert rig.slave.teleop.state.value != "following"  # (disabled by the gap, or clutched)
    assert np.linalg.norm(rig.tip_m() - tip0) < 1e-9


@pytest.mark.parametrize(
    ("events", "resume_ms"),
    [
        ((("clutch", 60, 1), ("clutch", 300, 0)), 350),  # a clutch cycle inside a gap
        ((("operator_present", 60, 0), ("operator_present", 300, 1)), 350),  # presence too
        # A tap (Joy 2: a press and a release in one event), in the stream: read as a
        # release, the teleop never clutched, and the repositioning in it was followed.
        ((("clutch", 60, 2),), 60),
    ],
    ids=["clutch cycle in a gap", "presence cycle in a gap", "clutch tap"],
)
def test_events_that_end_in_following_anchor_the_teleoperation_afresh(
    events: tuple[tuple[str, int, int], ...], resume_ms: int
) -> None:
    # The MTM is repositioned (0.3 rad, ≈ 12 cm) while the events come; when the PSM's
    # samples resume, the teleop follows again from where the MTM then is.
    rig = _Rig()
    for ms in range(50, 60):
        rig.tick(ms)
    tip0 = rig.tip_m()
    for which, ms, button in events:
        rig.pedal(which, ms, button)
    for ms in range(resume_ms, resume_ms + 100):
        rig.tick(ms, yaw_rad=0.3)
    assert rig.slave.teleop.state.value == "following"
    assert np.linalg.norm(rig.tip_m() - tip0) < 1e-9  # anchored afresh, not dragged along


def test_an_old_release_arriving_after_a_newer_press_is_refused() -> None:
    rig = _Rig()
    for ms in range(50, 700):
        if ms == 600:
            rig.pedal("clutch", 600, 1)
        if ms == 650:
            rig.pedal("clutch", 100, 0)  # reordered, or replayed: older than the press
        rig.tick(ms, yaw_rad=0.3 * min(1.0, max(0.0, (ms - 610) / 50)))
        if ms == 640:
            tip0 = rig.tip_m()
    assert rig.slave.clutch_in.rejected == 1
    assert rig.slave.teleop.state.value == "clutched"
    assert np.linalg.norm(rig.tip_m() - tip0) < 1e-9


def test_an_arm_busy_and_ready_again_during_a_stall_is_commanded_where_it_is() -> None:
    rig = _Rig()
    n_before = len(rig.commands())
    rig.state(100, busy=True)  # the arm moves on its own (homing, its clutch button) ...
    rig.state(700)  # ... and is ready again, all while the slave is stalled
    moved = Q_PSM + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    for ms in range(50, 801):
        rig.feed(ms, q_psm=moved)  # (the newest PSM sample survives, the MTM's too)
    for ms in range(801, 812):
        rig.tick(ms, q_psm=moved)
    after = rig.commands()[n_before:]
    assert after, "the slave commands again once settled"
    assert np.max(np.abs(after[0] - moved)) < 1e-12  # not the old setpoint 0.3 rad away


def test_the_psm_does_not_follow_an_mtm_that_is_not_ready() -> None:
    # Review finding: only the PSM's operating state was read, and the PSM followed an MTM
    # homing by itself (24.5 mm). The dVRK teleoperates only while both arms are ready;
    # once the MTM is, the teleoperation anchors afresh where it then is.
    rig = _Rig()
    tip0 = rig.tip_m()
    busy = codec.encode_operating_state(50 * MS, "ENABLED", False, True)
    rig.node.send(rig.k.mtm.operating_state, busy)
    for ms in range(50, 200):
        rig.tick(ms, yaw_rad=0.3 * min(1.0, (ms - 50) / 100))  # the MTM moves on its own
    assert rig.slave.teleop.state.value != "following"
    assert np.linalg.norm(rig.tip_m() - tip0) < 1e-9
    ready = codec.encode_operating_state(200 * MS, "ENABLED", True, False)
    rig.node.send(rig.k.mtm.operating_state, ready)
    for ms in range(200, 260):
        rig.tick(ms, yaw_rad=0.3)
    assert rig.slave.teleop.state.value == "following"
    assert np.linalg.norm(rig.tip_m() - tip0) < 1e-9  # anchored again, not dragged along
