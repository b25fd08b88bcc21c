"""The slave service on a loopback Zenoh session: it engages on the commanded PSM pose.

Under a tissue load the measured PSM joints differ from the commanded ones. Following
(re)starts must not step the command by that difference: with the MTM still, releasing
the clutch leaves servo_jp where it was (the dVRK anchors on setpoint_cp). The test
feeds PSM and MTM joint states and pedal events by hand, one 1 ms tick at a time, to a
lockstep slave (every sample taken by its stamp). Tolerance 1e-12 rad.
"""

from __future__ import annotations

import numpy as np

from hal.crtk import codec
from hal.interfaces import PEDAL_BUTTON, PedalState
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.node import Node
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session
from services.slave.node import SlaveService

TIMEOUT_S = 10.0
OFFSET = np.array([0.002, -0.002, -0.004, 0.0, 0.0, 0.0])  # measured − commanded [rad, m]


def _arm_ready(session, keys: Keys, stamp_ns: int, state: str = "ENABLED") -> None:  # type: ignore[no-untyped-def]
    """The PSM's operating state, as the dVRK publishes it (homed, not busy)."""
    session.put(
        keys.psm.operating_state, codec.encode_operating_state(stamp_ns, state, True, False)
    )


def test_releasing_the_clutch_under_load_does_not_step_the_command() -> None:
    keys = Keys(namespace="test_slave_anchor")
    psm, mtm = load_arm("psm"), load_arm("mtm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    q_mtm = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("slave", None, keys, session=session, ordered=True) as node:
            slave = SlaveService(node, lockstep=True, wait_s=TIMEOUT_S)
            commands: list[np.ndarray] = []

            def tick(k: int, clutch: PedalState | None = None, load: bool = True) -> None:
                ns = k * 1_000_000
                if clutch is not None:
                    session.put(
                        keys.footpedals.clutch, codec.encode_joy(ns, [PEDAL_BUTTON[clutch]])
                    )
                if k == 1:
                    joy = codec.encode_joy(ns, [PEDAL_BUTTON[PedalState.PRESSED]])
                    session.put(keys.footpedals.operator_present, joy)
                    _arm_ready(session, keys, ns)
                held = q_psm if slave.q_hold is None else slave.q_hold
                measured = held + OFFSET if load else held
                z = [0.0] * 6
                session.put(
                    keys.mtm.measured_js,
                    codec.encode_joint_state(ns, mtm.joint_names, q_mtm, [0.0] * 7),
                )
                session.put(
                    keys.psm.measured_js, codec.encode_joint_state(ns, psm.joint_names, measured, z)
                )
                assert slave.step(TIMEOUT_S)
                commands.append(np.array(slave.q_hold))

            tick(1, load=False)  # operator present, engaged on the first tick
            for k in range(2, 20):
                tick(k)  # following, the MTM still, the PSM held off by the load
            assert np.abs(commands[-1] - commands[1]).max() < 1e-12  # no drift while following
            tick(20, PedalState.PRESSED)
            for k in range(21, 30):
                tick(k)
            tick(30, PedalState.RELEASED)
            for k in range(31, 40):
                tick(k)
            assert np.abs(np.array(commands[-10:]) - commands[1]).max() < 1e-12


def _moving_mtm_commands(
    ticks: int,
    restarted: bool = False,
    release_at: int = 0,
    missing: range = range(0),
    rate_rad: float = 0.001,
    wait_s: float = TIMEOUT_S,
    garbled_clutch: tuple[int, ...] = (),
    period_ns: int = 1_000_000,
) -> list[np.ndarray]:
    """servo_jp of a lockstep slave (restarted or not) over ``ticks`` ticks, the operator
    present and the MTM turning ``rate_rad`` per tick on joint 1; a clutch release heard
    at ``release_at``; the MTM samples of the ticks in ``missing`` never sent (the slave
    waits ``wait_s`` [s] for each); at the ticks in ``garbled_clutch``, a clutch Joy
    that is no pedal event (no buttons, or an unknown value); samples ``period_ns``
    apart."""
    from services.slave.node import SlaveConfig

    keys = Keys(namespace="test_slave_moving")
    psm, mtm = load_arm("psm"), load_arm("mtm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    commands: list[np.ndarray] = []
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("slave", None, keys, session=session, ordered=True) as node:
            cfg = SlaveConfig(restarted=restarted)
            slave = SlaveService(node, cfg, lockstep=True, wait_s=wait_s)
            for k in range(1, ticks + 1):
                ns = k * period_ns
                if k == 1:
                    joy = codec.encode_joy(ns, [PEDAL_BUTTON[PedalState.PRESSED]])
                    session.put(keys.footpedals.operator_present, joy)
                    _arm_ready(session, keys, ns)
                if k == release_at:
                    joy = codec.encode_joy(ns, [PEDAL_BUTTON[PedalState.RELEASED]])
                    session.put(keys.footpedals.clutch, joy)
                if k in garbled_clutch:
                    bad = [] if k % 2 else [7]
                    session.put(keys.footpedals.clutch, codec.encode_joy(ns, bad))
                if k not in missing:
                    q_mtm = np.array([rate_rad * k, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
                    session.put(
                        keys.mtm.measured_js,
                        codec.encode_joint_state(ns, mtm.joint_names, q_mtm, [0.0] * 7),
                    )
                held = q_psm if slave.q_hold is None else slave.q_hold
                session.put(
                    keys.psm.measured_js,
                    codec.encode_joint_state(ns, psm.joint_names, held, [0.0] * 6),
                )
                assert slave.step(TIMEOUT_S)
                commands.append(np.array(slave.q_hold))
    return commands


def test_a_restarted_slave_holds_until_it_hears_the_clutch() -> None:
    # Review finding: a slave restarted while the surgeon held the clutch did not know it
    # (pedals are events) and followed the MTM being repositioned.
    first = _moving_mtm_commands(30)
    assert np.abs(first[-1] - first[1]).max() > 1e-4  # a first start follows at once [rad]
    again = _moving_mtm_commands(40, restarted=True, release_at=20)
    assert np.abs(np.array(again[:19]) - again[0]).max() < 1e-12  # held, MTM moving
    assert np.abs(again[-1] - again[19]).max() > 1e-4  # follows once the release is heard


def test_a_garbled_clutch_event_is_no_release() -> None:
    # Review finding: a Joy with no buttons, or buttons[0] = 7, decoded and read as
    # "released", so a restarted slave holding for the clutch followed the MTM. Such a
    # message is now refused (and counted); the slave holds until a real release.
    again = _moving_mtm_commands(40, restarted=True, release_at=30, garbled_clutch=(10, 16))
    assert np.abs(np.array(again[:29]) - again[0]).max() < 1e-12  # held, MTM moving
    assert np.abs(again[-1] - again[29]).max() > 1e-4  # follows once the release is heard


def test_the_rate_limits_hold_for_a_psm_publishing_faster_than_1_khz() -> None:
    # Review finding: every served sample was allowed 1 ms of motion, so at the dVRK's
    # 1.5 kHz the joints could reach 1.5× their rate limits. The MTM turns fast enough
    # (20 mrad per sample) for the IK to be rate-limited. Tolerance 1e-12 rad.
    from services.slave.node import SlaveConfig

    period_ns = round(1e9 / 1500.0)  # stamps in whole ns, as on the wire
    period_s = period_ns * 1e-9
    speed = np.asarray(SlaveConfig().max_joint_speed)
    commands = _moving_mtm_commands(40, rate_rad=0.02, period_ns=period_ns)
    steps = np.abs(np.diff(np.array(commands), axis=0))
    assert np.all(steps <= speed * period_s + 1e-12)
    assert steps.max(axis=0)[0] > 0.9 * speed[0] * period_s  # it was rate-limited


def test_a_psm_publishing_at_100_hz_gets_the_rate_limits_of_its_own_period() -> None:
    # Review finding: each served sample was allowed 1 ms of motion whatever the stream's
    # period, so at the dVRK console's default 10 ms the PSM moved at a tenth of its rate
    # limits and lagged the hand. The period is learnt from the stream (its first steps
    # still get 1 ms). Tolerance 1e-12 rad.
    from services.slave.node import SlaveConfig

    period_s = 0.01
    speed = np.asarray(SlaveConfig().max_joint_speed)
    # 30 mrad of MTM yaw per sample (within its joint range over 25 samples).
    commands = _moving_mtm_commands(25, rate_rad=0.03, period_ns=round(period_s * 1e9))
    steps = np.abs(np.diff(np.array(commands), axis=0))
    assert np.all(steps <= speed * period_s + 1e-12)
    # Far more than 1 ms at the rate limit would allow.
    assert steps[10:].max() > 3.0 * (speed * 0.001).max()


def test_a_gap_in_the_mtm_stream_disables_and_resuming_does_not_lurch() -> None:
    # Review finding: in lockstep, an MTM wait that timed out skipped the teleop update;
    # it stayed "following", and when the stream came back the PSM slewed (16 mm in the
    # reviewer's run) to where the unseen MTM motion had taken the target.
    commands = _moving_mtm_commands(60, missing=range(21, 41), rate_rad=0.002, wait_s=0.002)
    step = np.abs(np.diff(np.array(commands), axis=0)).max(axis=1)  # per tick [rad, m]
    assert step[:19].max() > 1e-4  # it followed before the gap
    assert step[19:40].max() < 1e-12  # held through the gap
    # Resumed: re-anchored where the MTM is now, so the command moves by the MTM's
    # 2 mrad per tick (scaled), as before the gap, not by the 40 mrad it turned unseen.
    assert step[40:].max() <= 1.5 * step[:19].max()


def test_the_slave_commands_the_psm_only_while_its_operating_state_lets_it() -> None:
    # Review finding: the slave streamed its hold setpoint whatever state the PSM was in;
    # an arm moved meanwhile (homing, its own clutch button) was stepped back to that
    # setpoint the moment it took commands again. Now nothing is sent while the arm says
    # it is not ready; once it is again, the slave settles and commands where the arm
    # then is. A state never heard counts as ready (the dVRK publishes changes only, and
    # a lockstep simulator stalls on every tick without a command). Tolerance 1e-12 rad.
    from pvf.zenoh_session import wait_until
    from services.slave.node import SETTLE_SAMPLES

    keys = Keys(namespace="test_slave_operating_state")
    psm, mtm = load_arm("psm"), load_arm("mtm")
    q_a = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    q_b = q_a + np.array([-0.3, 0.2, 0.05, -0.5, 0.0, 0.0])  # where homing left it
    sent: list[tuple[int, np.ndarray]] = []
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        sub = session.declare_subscriber(
            keys.psm.servo_jp,
            lambda s: sent.append(
                (
                    (js := codec.decode_joint_state(s.payload.to_bytes())).stamp_ns,
                    np.array(js.position),
                )
            ),
        )
        with Node("slave", None, keys, session=session, ordered=True) as node:
            slave = SlaveService(node, lockstep=True, wait_s=TIMEOUT_S)

            def tick(k: int, q: np.ndarray, state: str | None = None, busy: bool = False) -> None:
                ns = k * 1_000_000
                if state is not None:
                    payload = codec.encode_operating_state(ns, state, True, busy)
                    session.put(keys.psm.operating_state, payload)
                q_mtm = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
                session.put(
                    keys.mtm.measured_js,
                    codec.encode_joint_state(ns, mtm.joint_names, q_mtm, [0.0] * 7),
                )
                session.put(
                    keys.psm.measured_js,
                    codec.encode_joint_state(ns, psm.joint_names, q, [0.0] * 6),
                )
                assert slave.step(TIMEOUT_S)

            for k in range(1, 11):  # no state heard yet: as ready (the dVRK sends changes)
                tick(k, q_a)
            tick(11, q_a, "ENABLED")
            for k in range(12, 30):
                tick(k, q_a)
            tick(30, q_a, "ENABLED", busy=True)  # homing: the arm moves on its own
            for k in range(31, 50):
                tick(k, q_b)
            assert not slave.arm_ready  # and says so (SlaveState.arm_ready)
            tick(50, q_b, "ENABLED")
            for k in range(51, 70):
                tick(k, q_b)
            assert wait_until(lambda: len(sent) >= 10, TIMEOUT_S)
        sub.undeclare()
    ticks = [ns // 1_000_000 for ns, _ in sent]
    assert ticks[0] == 1  # a slave started after the arm's last change still commands
    assert not [k for k in ticks if 30 <= k < 50]  # nor while it was busy
    resumed = [(k, q) for k, (_, q) in zip(ticks, sent, strict=True) if k >= 50]
    # It settles before commanding again (the ready tick and the next few: quiet), ...
    assert resumed and 50 < resumed[0][0] <= 50 + SETTLE_SAMPLES
    # ... then commands where the arm is, not the setpoint it held before homing.
    assert np.abs(resumed[0][1] - q_b).max() < 1e-12
    assert np.abs(sent[0][1] - q_a).max() < 1e-12
