"""A stamp in the future, or a clock set back, does not stop the 1 kHz services.

Review findings: master, slave and engine waited for a sample "newer than the last one
served"; after one sample stamped 100 s ahead (or a simulator reset) every later sample
was older, and the service served nothing again, counting nothing. A stamp more than
CLOCK_RESTART_GAP_S behind the last one became a restarted clock; a later review showed
that a sample up to that far ahead still silenced the master or slave for its whole lead
(0.3 s: the arm's watchdog held it), counting nothing. Now such a sample waits for the
next one to tell (pvf.stamp_gate): an outlier costs itself only, and is counted.
Real services on a loopback Zenoh session, one sample at a time.
"""

from __future__ import annotations

import numpy as np
import pytest

from hal.crtk import codec
from hal.interfaces import PEDAL_BUTTON, PedalState
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.node import Node
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session
from services.master.node import MasterService
from services.slave.node import SETTLE_SAMPLES, SlaveService

WAIT_S = 5.0
MS = 1_000_000  # [ns]
# Stamps [ms] of the arm's stream, and which of them the service serves.
SCENARIOS = {
    # One sample stamped 100 s (or 0.3 s, within the restart gap) ahead of its stream:
    # held, then dropped and counted when the next sample follows the one before it.
    "outlier_100_s_ahead": ([*range(1, 6), 100_000, *range(6, 16)], 0, 1, [5]),
    "outlier_300_ms_ahead": ([*range(1, 6), 305, *range(6, 16)], 0, 1, [5]),
    # One old sample replayed (2 s old): held, then dropped and counted, not a restart.
    "old_sample_replayed": ([*range(2000, 2006), 5, *range(2006, 2016)], 0, 1, [6]),
    # The clock set back by a second: the first sample is held, the next confirms it.
    "clock_set_back": ([*range(1000, 1006), *range(1, 11)], 1, 0, [6]),
    # A real gap (the stream paused 0.3 s): the first sample after it is passed over.
    "gap_of_300_ms": ([*range(1, 6), *range(300, 311)], 0, 0, [5]),
}


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("service", ["master", "slave"])
def test_a_stamp_out_of_its_stream_never_silences_the_service(service: str, scenario: str) -> None:
    stamps_ms, restarts, outliers, held_at = SCENARIOS[scenario]
    keys = Keys(namespace=f"test_clock_{service}_{scenario}")
    mtm, psm = load_arm("mtm"), load_arm("psm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node(service, None, keys, session=session, ordered=True) as node:
            svc = MasterService(node) if service == "master" else SlaveService(node)
            enabled = codec.encode_operating_state(stamps_ms[0] * MS, "ENABLED", True, False)
            session.put(keys.psm.operating_state, enabled)  # the PSM takes commands
            served = []
            for ms in stamps_ms:
                ns = ms * MS
                mtm_js = codec.encode_joint_state(ns, mtm.joint_names, np.zeros(7), np.zeros(7))
                session.put(keys.mtm.measured_js, mtm_js)
                if service == "slave":
                    psm_js = codec.encode_joint_state(ns, psm.joint_names, q_psm, np.zeros(6))
                    session.put(keys.psm.measured_js, psm_js)
                # A held sample is not served: the step waits for the next, up to WAIT_S.
                served.append(svc.step(WAIT_S))
            assert [i for i, ok in enumerate(served) if not ok] == held_at
            assert svc.clock_restarts == restarts
            health = node.input_health()
            assert health.rejected == outliers
            if outliers:
                assert "out of its stream" in health.last_error
            assert svc.gate.last_s == pytest.approx(stamps_ms[-1] * 1e-3, abs=1e-12)
            # Its 1 kHz command stream is on the encoder's fast path (a names list never was).
            assert codec._SENT_LAYOUTS[id(svc.names)][0] is svc.names


def _slave_run(  # type: ignore[no-untyped-def]
    keys: Keys, session, mtm_stamps_ms, psm_stamps_ms, lockstep=True, mtm_shift_from=None
):
    """(teleop states, input health, clock restarts, PSM command tips (N, 3) [m], whether
    each PSM sample was served) of a
    slave fed one MTM and one PSM sample per tick (the MTM's first, as the simulator
    sends them); the MTM's joint 1 is 0.25 rad further from index ``mtm_shift_from`` on
    (a reset world), otherwise it moves 2 mrad per tick. The PSM tracks its commands."""
    mtm, psm = load_arm("mtm"), load_arm("psm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    with Node("slave", None, keys, session=session, ordered=True) as node:
        slave = SlaveService(node, lockstep=lockstep, wait_s=0.05)
        present = codec.encode_joy(psm_stamps_ms[0] * MS, [PEDAL_BUTTON[PedalState.PRESSED]])
        session.put(keys.footpedals.operator_present, present)
        enabled = codec.encode_operating_state(psm_stamps_ms[0] * MS, "ENABLED", True, False)
        session.put(keys.psm.operating_state, enabled)
        states, tips, served = [], [], []
        for k, (mtm_ms, psm_ms) in enumerate(zip(mtm_stamps_ms, psm_stamps_ms, strict=True)):
            q_mtm = np.array([0.002 * k, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
            if mtm_shift_from is not None:
                q_mtm[0] = 0.25 if k >= mtm_shift_from else 0.0
            session.put(
                keys.mtm.measured_js,
                codec.encode_joint_state(mtm_ms * MS, mtm.joint_names, q_mtm, [0.0] * 7),
            )
            held = q_psm if slave.q_hold is None else slave.q_hold
            session.put(
                keys.psm.measured_js,
                codec.encode_joint_state(psm_ms * MS, psm.joint_names, held, [0.0] * 6),
            )
            served.append(slave.step(WAIT_S))
            states.append(slave.teleop.state.value)
            tips.append(slave.ik.forward(slave.q_hold)[0].copy())
        health = node.input_health()
        return states, health, slave.clock_restarts, np.array(tips), served


def test_a_lockstep_slave_follows_again_after_an_mtm_sample_stamped_ahead() -> None:
    # Review finding: the lockstep slave took the MTM sample stamped 100 s as its tick's,
    # and every later wait returned it (in order, already "at or after" the tick): the
    # teleop stayed disabled, the MTM samples queued unread, nothing counted.
    stamps = list(range(1, 81))
    mtm = [100_000 if ms == 20 else ms for ms in stamps]
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        states, health, _, _, served = _slave_run(
            Keys(namespace="test_ls_glitch"), session, mtm, stamps
        )
    assert all(served)
    assert states[18] == "following" and states[19] == "disabled"  # the tick it replaced
    assert states[20:] == ["following"] * 60
    assert health.rejected == 1 and "ran ahead of the one due" in health.last_error


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_restarted_clock_re_engages_the_teleop_without_moving_the_psm(lockstep: bool) -> None:
    # Review findings: (1) after the clocks went back, the lockstep slave's MTM inbox
    # held the old clock's sample, which answered every wait on the new clock: disabled
    # until the new clock passed the old one (969 ticks in the review's run). (2) Fixing
    # that by dropping the queue dropped the new clock's first MTM sample too, and the
    # teleop followed on with the old anchors: a reset world with the MTM elsewhere moved
    # the PSM by the MTM's displacement (20.4 mm; in real time this predated the fix).
    # Now the slave sends nothing for a few samples, then commands where the arm is, and
    # the teleop anchors again.
    stamps = [*range(1000, 1031), *range(1, 61)]
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        states, health, restarts, tips, served = _slave_run(
            Keys(namespace=f"test_restart_{lockstep}"),
            session,
            stamps,
            stamps,
            lockstep=lockstep,
            mtm_shift_from=31,
        )
    assert restarts == 1 and health.rejected == 0
    # The new clock's first sample is held (a restart or a replay?); the next confirms.
    assert served == [True] * 31 + [False] + [True] * 59
    # Then SETTLE_SAMPLES samples with nothing commanded, the teleop off; it anchors
    # again on the tick after the command is set to where the arm is.
    settle = 32 + SETTLE_SAMPLES
    assert states[31] == "following" and states[32:settle] == ["disabled"] * SETTLE_SAMPLES
    assert states[settle:] == ["following"] * (91 - settle)
    # The MTM moved only across the reset: the PSM's command stays put (tolerance 1 µm,
    # the IK's convergence).
    assert np.abs(tips[31:] - tips[30]).max() < 1e-6


@pytest.mark.parametrize("first_tick", [0, 5001])
def test_a_lockstep_master_waits_only_for_commands_computed_from_its_own_reports(
    first_tick: int,
) -> None:
    # Review finding: a master restarted by the supervisor in lockstep waited for the
    # command scheduled from a report of its predecessor, while the engine waited for
    # this master's state: each tick ran into the wait's timeout and the system stalled.
    # A master started at tick 0 waits as before (the lockstep stays deterministic).
    keys = Keys(namespace=f"test_restart_{first_tick}")
    mtm = load_arm("mtm")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node, lockstep=True, wait_s=0.0)
            waited: list[float] = []
            real_wait = svc._scheduled_command

            def scheduled(need_t: float):  # type: ignore[no-untyped-def]
                waited.append(need_t)
                return real_wait(need_t)

            svc._scheduled_command = scheduled  # type: ignore[method-assign]
            for k in range(first_tick, first_tick + 12):
                js = codec.encode_joint_state(
                    k * 1_000_000, mtm.joint_names, np.zeros(7), np.zeros(7)
                )
                session.put(keys.mtm.measured_js, js)
                assert svc.step(WAIT_S)
    first_s = first_tick * 1e-3
    assert waited, "it never waited for a scheduled command"
    # Every wait is for a command computed from a report at or after its first tick.
    assert min(waited) >= first_s - 0.5e-3 - 1e-12
    if first_tick == 0:
        assert len(waited) == 10  # ticks 2..11, as before


def command(t_s: float, seq: int) -> bytes:
    """An engine's fixture command computed at ``t_s`` [s] (100 N/m, every axis)."""
    from pvf.messages import FixtureCommandMsg, encode

    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    return encode(
        FixtureCommandMsg(
            t_s=t_s, seq=seq, x_d_m=(0.0, 0.0, 0.0), projector=eye,
            stiffness_n_per_m=100.0, damping_n_s_per_m=0.0,
        )
    )  # fmt: skip


def test_a_lockstep_master_forgets_the_old_clocks_commands_at_a_restart() -> None:
    # Diff review: the lockstep command inbox is in order; after a clock restart the old
    # clock's command (stamped 30 s) satisfied every wait for a stamp on the new clock,
    # and the new clock's commands stayed queued behind it.
    keys = Keys(namespace="test_restart_commands")
    mtm = load_arm("mtm")

    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node, lockstep=True, wait_s=0.0)

            def tick(k: int, served: bool = True) -> None:
                js = codec.encode_joint_state(
                    k * 1_000_000, mtm.joint_names, np.zeros(7), np.zeros(7)
                )
                session.put(keys.mtm.measured_js, js)
                assert svc.step(WAIT_S) is served

            for seq, stamp in ((7, 30.0), (8, 30.005), (9, 30.010)):
                session.put(keys.pvf.vf_command, command(stamp, seq))
            for k in range(30_000, 30_008):
                tick(k)
            assert svc.cmd is not None and svc.cmd.t_s >= 30.0  # a command of the old clock
            tick(0, served=False)  # far behind: held until the next sample tells
            tick(1)  # which confirms that the clock restarted
            assert svc.clock_restarts == 1 and svc.cmd is None
            # The engine's first command on the new clock, from the master's report at 0.
            session.put(keys.pvf.vf_command, command(0.0, 1))
            tick(2)
            tick(3)  # the command computed from the report at t = 0 is due
            assert svc.cmd_seq == 1 and svc.cmd is not None and svc.cmd.t_s == 0.0


def test_the_engine_drops_a_master_state_stamped_ahead_and_serves_the_next() -> None:
    # The engine waited for a master state "newer than the last one served" too: one
    # stamped 0.3 s ahead silenced it for 0.3 s (the master's command watchdog then faded
    # the fixture out). Master states every 5 ms, one of them 0.3 s ahead.
    from pvf.messages import MasterState, encode
    from services.vf_engine.node import EngineService

    stamps_ms = [5 * k for k in range(1, 11)]
    stamps_ms[4] += 300
    keys = Keys(namespace="test_clock_engine")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("vf_engine", None, keys, session=session, ordered=True) as node:
            engine = EngineService(node)
            served = []
            for seq, ms in enumerate(stamps_ms):
                state = MasterState(
                    t_s=ms * 1e-3,
                    seq=seq,
                    x_m=(0.0, 0.0, 0.0),
                    xdot_m_per_s=(0.0, 0.0, 0.0),
                    f_h_hat_n=(0.0, 0.0, 0.0),
                    f_vf_n=(0.0, 0.0, 0.0),
                    spring_energy_j=0.0,
                    damping_power_w=0.0,
                    ticks=5 * (seq + 1),
                    work_j=0.0,
                    dissipated_j=0.0,
                    stiffness_n_per_m=0.0,
                    dt_s=0.001,
                    command_seq=-1,
                    command_fresh=False,
                )
                session.put(keys.pvf.master_state, encode(state))
                served.append(engine.step(WAIT_S))
            health = node.input_health()
    assert served == [True] * 4 + [False] + [True] * 5
    assert (engine.clock_restarts, health.rejected) == (0, 1)
    assert "out of its stream" in health.last_error


def test_a_lockstep_master_passes_over_a_command_stamped_ahead_and_counts_it() -> None:
    # Fault campaign finding: a copy of the current command stamped 0.3 s ahead answered
    # every later wait (it was "at or after" each tick's due stamp), its seq was the one
    # in force so it was never adopted either, and the engine's real commands queued
    # behind it: the fixture faded out for the lead, nothing counted.
    keys = Keys(namespace="test_command_ahead")
    mtm = load_arm("mtm")

    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node, lockstep=True, wait_s=0.0)
            for seq in range(12):  # the engine's commands, one per 5 ms report
                session.put(keys.pvf.vf_command, command(0.005 * seq, seq))
                if seq == 4:  # the copy of command 4, stamped 0.3 s ahead
                    session.put(keys.pvf.vf_command, command(0.005 * seq + 0.3, seq))
            adopted = []
            for k in range(60):
                js = codec.encode_joint_state(
                    k * 1_000_000, mtm.joint_names, np.zeros(7), np.zeros(7)
                )
                session.put(keys.mtm.measured_js, js)
                assert svc.step(WAIT_S)
                adopted.append(svc.cmd_seq)
            health = node.input_health()
    # Each command adopted in turn, none skipped, none held up by the copy.
    assert sorted(set(adopted) - {-1}) == list(range(max(adopted) + 1)) and max(adopted) >= 9
    assert health.rejected == 1 and "ran ahead of the one due" in health.last_error


@pytest.mark.parametrize("lockstep", [False, True])
def test_two_old_psm_samples_replayed_never_step_the_command_past_its_rate_limit(
    lockstep: bool,
) -> None:
    # Review finding: a pair of consecutive old samples passes the gate's restart check
    # (the second follows the first), and the slave set its command to their measured
    # joints: 78 times the rate limit in one tick. Now the command walks there and back
    # at the rate limits. The MTM sweeps its yaw; the PSM tracks its commands.
    keys = Keys(namespace=f"test_two_replays_{lockstep}")
    mtm, psm = load_arm("mtm"), load_arm("psm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("slave", None, keys, session=session, ordered=True) as node:
            slave = SlaveService(node, lockstep=lockstep, wait_s=0.05)
            present = codec.encode_joy(1000 * MS, [PEDAL_BUTTON[PedalState.PRESSED]])
            session.put(keys.footpedals.operator_present, present)
            enabled = codec.encode_operating_state(1000 * MS, "ENABLED", True, False)
            session.put(keys.psm.operating_state, enabled)
            sent: dict[int, bytes] = {}
            commands = []
            for k in range(720):
                replayed = {700: 10, 701: 11}.get(k)  # ticks 10 and 11 sent again
                q_mtm = np.array([0.3 * np.sin(k / 300), 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
                mtm_ms = 1000 + (k if replayed is None or not lockstep else replayed)
                session.put(
                    keys.mtm.measured_js,
                    codec.encode_joint_state(mtm_ms * MS, mtm.joint_names, q_mtm, [0.0] * 7),
                )
                if replayed is None:
                    held = q_psm if slave.q_hold is None else slave.q_hold
                    sent[k] = codec.encode_joint_state(
                        (1000 + k) * MS, psm.joint_names, held, [0.0] * 6
                    )
                    payload = sent[k]
                else:
                    payload = sent[replayed]
                session.put(keys.psm.measured_js, payload)
                slave.step(WAIT_S)
                commands.append(slave.q_hold.copy())  # type: ignore[union-attr]
    limit = slave.ik.max_speed * 1e-3  # per 1 ms tick
    steps = np.abs(np.diff(np.array(commands), axis=0)) / limit
    assert steps.max() <= 1.0 + 1e-9, (int(steps.max(axis=1).argmax()), float(steps.max()))
