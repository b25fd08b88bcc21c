"""A stamp in the future, or a clock set back, does not stop the 1 kHz services for good.

Review finding: master, slave and engine waited for a sample "newer than the last one
served"; after one sample stamped 100 s ahead (or a simulator reset) every later sample
was older, and the service served nothing again, counting nothing. A stamp more than
CLOCK_RESTART_GAP_S behind the last one is now a restarted clock: served, and counted.
Real services on a loopback Zenoh session, one sample at a time.
"""

from __future__ import annotations

import numpy as np
import pytest

from hal.crtk import codec
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.node import Node
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session
from services.master.node import MasterService
from services.slave.node import SlaveService

WAIT_S = 5.0
STAMPS_NS = [k * 1_000_000 for k in range(1, 6)] + [100 * 10**9]
STAMPS_NS += [k * 1_000_000 for k in range(6, 16)]  # the right clock again


@pytest.mark.parametrize("service", ["master", "slave"])
def test_a_glitch_stamped_100_s_ahead_is_survived_and_counted(service: str) -> None:
    keys = Keys(namespace=f"test_clock_{service}")
    mtm, psm = load_arm("mtm"), load_arm("psm")
    q_psm = np.array([0.0, 0.35, 0.12, 0.0, 0.0, 0.0])
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node(service, None, keys, session=session, ordered=True) as node:
            svc = MasterService(node) if service == "master" else SlaveService(node)
            served = []
            for ns in STAMPS_NS:
                mtm_js = codec.encode_joint_state(ns, mtm.joint_names, np.zeros(7), np.zeros(7))
                session.put(keys.mtm.measured_js, mtm_js)
                if service == "slave":
                    psm_js = codec.encode_joint_state(ns, psm.joint_names, q_psm, np.zeros(6))
                    session.put(keys.psm.measured_js, psm_js)
                served.append(svc.step(WAIT_S))
            assert all(served)
            assert svc.clock_restarts == 1
            assert svc.last_t == pytest.approx(0.015, abs=1e-12)
            # Its 1 kHz command stream is on the encoder's fast path (a names list never was).
            assert codec._SENT_LAYOUTS[id(svc.names)][0] is svc.names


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
            real_wait = svc.cmd_in.wait_stamp

            def wait_stamp(at_least_s: float, timeout_s: float):  # type: ignore[no-untyped-def]
                waited.append(at_least_s)
                return real_wait(at_least_s, timeout_s)

            svc.cmd_in.wait_stamp = wait_stamp  # type: ignore[method-assign]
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


def test_a_lockstep_master_forgets_the_old_clocks_commands_at_a_restart() -> None:
    # Diff review: the lockstep command inbox is in order; after a clock restart the old
    # clock's command (stamped 30 s) satisfied every wait for a stamp on the new clock,
    # and the new clock's commands stayed queued behind it.
    from pvf.messages import FixtureCommandMsg, encode

    keys = Keys(namespace="test_restart_commands")
    mtm = load_arm("mtm")
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

    def command(t_s: float, seq: int) -> bytes:
        return encode(
            FixtureCommandMsg(
                t_s=t_s, seq=seq, x_d_m=(0.0, 0.0, 0.0), projector=eye,
                stiffness_n_per_m=100.0, damping_n_s_per_m=0.0,
            )
        )  # fmt: skip

    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node, lockstep=True, wait_s=0.0)

            def tick(k: int) -> None:
                js = codec.encode_joint_state(
                    k * 1_000_000, mtm.joint_names, np.zeros(7), np.zeros(7)
                )
                session.put(keys.mtm.measured_js, js)
                assert svc.step(WAIT_S)

            for seq, stamp in ((7, 30.0), (8, 30.005), (9, 30.010)):
                session.put(keys.pvf.vf_command, command(stamp, seq))
            for k in range(30_000, 30_008):
                tick(k)
            assert svc.cmd is not None and svc.cmd.t_s >= 30.0  # a command of the old clock
            tick(0)  # the clock restarts
            assert svc.clock_restarts == 1 and svc.cmd is None
            # The engine's first command on the new clock, from the master's report at 0.
            session.put(keys.pvf.vf_command, command(0.0, 1))
            tick(1)
            tick(2)  # schedules the command computed from the report at t = 0
            assert svc.cmd_seq == 1 and svc.cmd is not None and svc.cmd.t_s == 0.0
