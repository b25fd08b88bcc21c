"""The master commands the MTM only while its operating state lets it.

A torque sent to a homing, disabled or faulted MTM would fight its own controller, and a
fixture kept through such a spell would come back on the hand at full stiffness from a
command computed before it. The master service runs on a loopback session (real time, so
it renders the newest command), fed MTM joint states, fixture commands and operating states
by hand, one 1 ms tick at a time. Tolerances: 1e-12 J on the port's work, 1e-9 N/m.
"""

from __future__ import annotations

import numpy as np

from hal.crtk import codec
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.messages import FixtureCommandMsg, MasterState, decode, encode, vec3
from pvf.node import Node
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session, wait_until
from services.master.core import MasterConfig
from services.master.node import MasterService

TIMEOUT_S = 10.0
Q0 = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
Q_HOMED = Q0 + np.array([0.2, -0.1, 0.15, 0.3, 0.0, 0.0, 0.0])  # where homing left it
EYE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _run(
    config: MasterConfig,
) -> tuple[MasterService, dict[int, float], list[int], list[MasterState]]:
    """Ticks 1–70: ready, busy (homing) at 20, ready again at 40. Returns the service,
    the stiffness rendered per tick, the ticks whose torque was sent, and the states."""
    keys = Keys(namespace="test_master_arm_state")
    desc = load_arm("mtm")
    sent: list[int] = []
    states: list[MasterState] = []
    k_at: dict[int, float] = {}
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        subs = [
            session.declare_subscriber(
                keys.mtm.servo_jf,
                lambda s: sent.append(
                    codec.decode_joint_state(s.payload.to_bytes()).stamp_ns // 1_000_000
                ),
            ),
            session.declare_subscriber(
                keys.pvf.master_state,
                lambda s: states.append(decode(MasterState, s.payload.to_bytes())),
            ),
        ]
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node, config)
            x0 = svc.core.dynamics.terms(Q0, np.zeros(7)).x_m

            def command(seq: int, stamp_s: float) -> None:
                msg = FixtureCommandMsg(
                    t_s=stamp_s, seq=seq, x_d_m=vec3(x0 + np.array([0.004, 0.0, 0.0])),
                    projector=EYE, stiffness_n_per_m=500.0, damping_n_s_per_m=0.0,
                )  # fmt: skip
                session.put(keys.pvf.vf_command, encode(msg))

            for k in range(1, 71):
                ns = k * 1_000_000
                if k in (20, 40):
                    payload = codec.encode_operating_state(ns, "ENABLED", True, k == 20)
                    session.put(keys.mtm.operating_state, payload)
                if 2 <= k < 19 or k >= 46:  # the engine's commands, computed a tick before
                    command(k, k * 1e-3 - 0.5e-3)
                elif 40 <= k < 46:  # one computed before the spell, arriving after it
                    command(19, 18.5e-3)
                q = Q_HOMED if k > 20 else Q0
                session.put(
                    keys.mtm.measured_js,
                    codec.encode_joint_state(ns, desc.joint_names, q, np.zeros(7)),
                )
                assert svc.step(TIMEOUT_S)
                k_at[k] = svc.core.gate.k_rendered
                if k == 30 and config.require_arm_ready:
                    assert not svc.arm_ready
                    assert svc.core.observer.residual.tolist() == [0.0] * 7  # restarted
            svc.on_stop()
            assert wait_until(lambda: states and states[-1].t_s >= 0.065, TIMEOUT_S)
            # The last tick's torque, then the stop torque (the arm is ready): both in.
            assert wait_until(lambda: sent.count(70) == 2, TIMEOUT_S), sent[-3:]
        for sub in subs:
            sub.undeclare()
    return svc, k_at, sent, states


def test_nothing_is_sent_to_a_busy_mtm_and_the_fixture_returns_only_through_a_new_command():
    svc, k_at, sent, states = _run(MasterConfig())
    assert k_at[10] == 500.0 and k_at[19] == 500.0  # rendered while ready
    assert not [k for k in sent if 20 <= k < 40]  # nothing while homing ...
    assert 1 in sent and 40 in sent and 70 in sent  # ... before and after it
    # A command computed before the spell renders nothing after it (the stale cap), ...
    assert all(k_at[k] == 0.0 for k in range(20, 46))
    # ... one computed after it brings the fixture back.
    assert abs(k_at[46] - 500.0) < 1e-9
    busy = [s for s in states if 20e-3 <= s.t_s < 40e-3]
    assert busy and not any(s.arm_ready for s in busy)  # the engine and `pvf status` know
    assert all(s.fixture_share == 0.0 and not s.command_fresh for s in busy)
    assert all(s.arm_ready for s in states if s.t_s < 20e-3 or s.t_s >= 40e-3)
    # The handle moved (homing) while no force was applied: the port metered no work for
    # it. Computed through it, the spring's force times that jump would enter the tank.
    before = next(s for s in reversed(states) if s.t_s < 20e-3)
    during = busy[-1]
    moved = np.linalg.norm(np.subtract(during.x_m, before.x_m))
    assert moved > 0.01  # [m]
    assert abs(during.work_j - before.work_j) < 1e-12
    assert svc.arm_ready


def test_the_operating_state_can_be_ignored():
    _, k_at, sent, _ = _run(MasterConfig(require_arm_ready=False))
    assert set(range(1, 71)) <= set(sent)
    assert k_at[30] == 500.0


def test_a_not_ready_spell_across_a_clock_restart_ends_on_the_new_clock():
    # Review finding: release() kept the stale episode of the old clock when the first
    # ticks after a restart were not ready, so no command of the new clock could end it
    # (the fixture off for good). Pure master core. Tolerance: exact.
    from services.master.core import MasterCore
    from services.vf_engine.io_types import FixtureCommand

    core = MasterCore(load_arm("mtm"))
    x0 = core.dynamics.terms(Q0, np.zeros(7)).x_m
    P = np.eye(3)

    def cmd(t_s: float) -> FixtureCommand:
        return FixtureCommand(t_s, x0 + np.array([0.004, 0.0, 0.0]), P, 500.0, 0.0)

    for k in range(1, 60):  # the old clock at 10 s
        t = 10.0 + k * 1e-3
        tick = core.step(t, Q0, np.zeros(7), cmd(t - 0.5e-3))
    assert tick.stiffness_n_per_m == 500.0
    for k in range(60, 63):  # the arm faults on the old clock: a spell begins there
        core.release(10.0 + k * 1e-3, Q0, np.zeros(7))
    core.restart_clock()
    for k in range(1, 4):  # the new clock, the arm not ready yet
        core.release(k * 1e-3, Q0, np.zeros(7))
    ks = [core.step(k * 1e-3, Q0, np.zeros(7), cmd(k * 1e-3 - 0.5e-3)).stiffness_n_per_m
          for k in range(4, 10)]  # fmt: skip
    assert ks[-1] == 500.0
