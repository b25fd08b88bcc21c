"""Bad commands are rejected with a typed error, counted, and change nothing; commands just
beyond the limits are clamped and say so; joint names may reorder a command.

"Change nothing": after each rejected command the arm's command state and MuJoCo's state
are bitwise what they were, and stepping on gives bitwise the same run as a twin world that
never saw the bad commands.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hal.interfaces import OperatingState
from hal.mujoco import (
    CommandRangeError,
    CommandShapeError,
    DeviceStateError,
    NonFiniteCommandError,
    Scenario,
    SimRunner,
    UnknownJointError,
)
from hal.mujoco.devices import EFFORT_REJECT_FACTOR, POSITION_TOLERANCE, SimArm


def _bad_commands(arm: SimArm) -> list[tuple[str, Any, dict[str, Any], type[Exception]]]:
    n = len(arm.joint_names)
    q = arm.measured_js().position
    plant = arm._plant
    span = plant.qmax - plant.qmin
    far = q.copy()
    far[1] = plant.qmax[1] + 1.5 * POSITION_TOLERANCE * span[1]
    nan, inf = q.copy(), np.zeros(n)
    nan[0], inf[n - 1] = np.nan, -np.inf
    huge = np.zeros(n)
    huge[0] = 1.5 * EFFORT_REJECT_FACTOR * plant.ftmax[0]
    names = list(arm.joint_names)
    return [
        ("servo_jp", nan, {}, NonFiniteCommandError),
        ("servo_jf", inf, {}, NonFiniteCommandError),
        ("servo_jp", q[:-1], {}, CommandShapeError),
        ("servo_jf", np.zeros(n + 1), {}, CommandShapeError),
        ("servo_jp", np.zeros((n, 1)), {}, CommandShapeError),
        ("servo_jf", "not a vector", {}, CommandShapeError),
        ("servo_jp", far, {}, CommandRangeError),
        ("servo_jf", huge, {}, CommandRangeError),
        ("servo_jp", q, {"names": [*names[:-1], "elbow"]}, UnknownJointError),
        ("servo_jf", np.zeros(n), {"names": names[:-1] + names[:1]}, UnknownJointError),
    ]


def _state(runner: SimRunner) -> list[np.ndarray]:
    d = runner.world.data
    out = [d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.xfrc_applied.copy()]
    for plant in (runner.world.mtm, runner.world.psm):
        out += [
            plant.effort_command.copy(),
            plant.pid.reference.copy(),
            plant.pid.reference_velocity.copy(),
            np.array([plant.mode == "position"]),
        ]
    return out


@pytest.mark.parametrize("arm_name", ["MTMR", "PSM1"])
def test_bad_commands_are_rejected_counted_and_not_applied(
    static_scenario: Scenario, arm_name: str
) -> None:
    runner, twin = SimRunner(static_scenario), SimRunner(static_scenario)
    runner.connect()
    twin.connect()
    runner.run_lockstep(50)
    twin.run_lockstep(50)
    arm = runner.mtm if arm_name == "MTMR" else runner.psm
    other = runner.psm if arm is runner.mtm else runner.mtm
    for k, (command, value, kwargs, error) in enumerate(_bad_commands(arm), start=1):
        before = _state(runner)
        with pytest.raises(error, match=arm_name):
            getattr(arm, command)(value, **kwargs)
        assert arm.rejected == k
        for x, y in zip(before, _state(runner), strict=True):
            assert np.array_equal(x, y, equal_nan=True)
    assert other.rejected == 0
    runner.run_lockstep(200)
    twin.run_lockstep(200)
    for x, y in zip(_state(runner), _state(twin), strict=True):
        assert np.array_equal(x, y)


def test_commands_to_a_closed_arm_are_rejected_and_counted(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    arm = runner.psm
    assert arm.operating_state() is OperatingState.DISABLED
    with pytest.raises(DeviceStateError):
        arm.servo_jp(np.array(static_scenario.psm.q0))
    with pytest.raises(DeviceStateError):
        arm.measured_js()
    assert arm.rejected == 1
    with arm:
        assert arm.operating_state() is OperatingState.ENABLED
        arm.servo_jp(np.array(static_scenario.psm.q0))
    assert arm.operating_state() is OperatingState.DISABLED
    with pytest.raises(DeviceStateError):
        arm.servo_jf(np.zeros(6))
    assert arm.rejected == 2


def test_slightly_out_of_range_commands_are_clamped(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    psm = runner.psm
    plant = runner.world.psm
    q = np.array(static_scenario.psm.q0)
    q[2] = plant.qmax[2] + 0.5 * POSITION_TOLERANCE * (plant.qmax[2] - plant.qmin[2])
    sent = psm.servo_jp(q)
    assert sent.clamped
    assert sent.value[2] == plant.qmax[2]
    np.testing.assert_array_equal(plant.pid.reference, sent.value)
    tau = np.zeros(6)
    tau[0] = -2.0 * plant.ftmax[0]
    sent = psm.servo_jf(tau)
    assert sent.clamped
    assert sent.value[0] == -plant.ftmax[0]
    assert not psm.servo_jf(np.zeros(6)).clamped
    assert psm.rejected == 0


def test_joint_names_reorder_a_command(static_scenario: Scenario) -> None:
    runner = SimRunner(static_scenario)
    runner.connect()
    names = list(runner.psm.joint_names)
    effort = np.arange(6) * 0.01
    sent = runner.psm.servo_jf(effort[::-1].copy(), names=names[::-1])
    np.testing.assert_array_equal(sent.value, effort)
    np.testing.assert_array_equal(runner.world.psm.effort_command, effort)


def test_the_dvrk_consoles_joint_names_are_taken_as_the_arms_own(
    static_scenario: Scenario,
) -> None:
    # The slave names its servo_jp joints as the real PSM does (outer_yaw, ...); the
    # simulated arm takes them in that order, and refuses them reordered (by index only).
    runner = SimRunner(static_scenario)
    runner.connect()
    console = runner.psm.console_joint_names
    assert console is not None and console != runner.psm.joint_names
    q = runner.psm.measured_js().position + 0.01
    sent = runner.psm.servo_jp(q.copy(), names=console)
    np.testing.assert_array_equal(sent.value, q)
    with pytest.raises(UnknownJointError):
        runner.psm.servo_jp(q[::-1].copy(), names=console[::-1])


def _hand_fed_server(runner: SimRunner) -> Any:
    """A real-time SimServer around ``runner`` whose command inboxes are fed by hand
    (:func:`_offer_mtm_command`), with no Zenoh session."""
    from hal.crtk import codec
    from hal.mujoco.zenoh_server import SimServer, _Command
    from pvf.inbox import Inbox
    from pvf.keys import Keys
    from pvf.node import crtk_stamp_s
    from pvf.zenoh_session import loopback_router_settings

    server = SimServer(runner, loopback_router_settings(7447), Keys(), lockstep=False)
    server._jf = _Command(Inbox("MTMR/servo_jf", codec.decode_joint_state, crtk_stamp_s))
    server._jp = _Command(Inbox("PSM1/servo_jp", codec.decode_joint_state, crtk_stamp_s))
    return server


def _offer_mtm_command(server: Any, runner: SimRunner, k: int, payload: bytes) -> None:
    """The servo_jf ``payload`` arrives, and the server applies what it may at tick ``k``."""
    from pvf.channels import ReceivedSample

    server._jf.inbox.channel.put(ReceivedSample("MTMR/servo_jf", payload, None, 0))
    server._apply(server._jf, runner.mtm, k * 1e-3, k * 1e-3, "MTM servo_jf", effort=True)


@pytest.mark.parametrize("lead_ms", [1, 25, 31, 5000])
def test_a_command_stamped_after_the_tick_is_rejected_and_masks_nothing(
    static_scenario: Scenario, lead_ms: int
) -> None:
    # Review finding: a servo_jf stamped up to the watchdog (30 ms) ahead was applied and
    # moved the stream's last stamp ahead, so every valid command after it was dropped,
    # uncounted, for the whole lead: the glitched torque stayed on the arm for 26 ticks.
    from hal.crtk import codec

    with SimRunner(static_scenario) as runner:
        server = _hand_fed_server(runner)
        arm, names = runner.mtm, runner.mtm.joint_names
        ok, bad = np.zeros(7), np.zeros(7)
        ok[1], bad[1] = 0.1, 3.0  # [N m], both within ftmax
        applied = []
        for k in range(1, 60):
            glitch = k == 10
            stamp_ns = k * 1_000_000 + (lead_ms * 1_000_000 if glitch else 0)
            payload = codec.encode_joint_state(stamp_ns, names, [], [], bad if glitch else ok)
            _offer_mtm_command(server, runner, k, payload)
            applied.append(float(arm._plant.effort_command[1]))
        assert 3.0 not in applied
        assert applied[10:] == [0.1] * 49  # the next valid command at once, every tick
        assert server.stats.rejected_commands == 1
        assert "in the future" in server.stats.last_error


def test_commands_the_arm_refuses_do_not_keep_the_watchdog_from_holding(
    static_scenario: Scenario,
) -> None:
    # Review finding: the watchdog aged the newest command received, applied or not, so
    # a stream of servo_jf the arm refuses (6 efforts for 7 joints) kept the MTM on its
    # last valid torque for as long as it came. Now it ages the last one applied: held
    # once the watchdog's 30 ms have passed since then, as with no commands at all.
    from hal.crtk import codec

    with SimRunner(static_scenario) as runner:
        server = _hand_fed_server(runner)
        arm, names = runner.mtm, runner.mtm.joint_names
        tau = np.zeros(7)
        tau[1] = 0.1  # [N m]
        for k in range(1, 80):
            good = k == 1
            payload = codec.encode_joint_state(
                k * 1_000_000, names if good else names[:6], [], [], tau if good else tau[:6]
            )
            _offer_mtm_command(server, runner, k, payload)
            if k == 30:
                assert not server._jf.holding  # within the watchdog: the torque stands
        assert server._jf.holding and server.stats.watchdog_holds > 0
        assert arm._plant.mode.value == "position"  # held where it was, no torque
        assert server.stats.rejected_commands == 78
