"""The master renders only a fixture command newer than the one in hand.

Review finding: in real time the master took any command whose seq differed from the one in
hand, and judged it by its age alone, so a command computed before the one in hand and
delivered after it (k = 500 N/m, sent before the clutch) came back on the hand after the
engine had sent k = 0. The master service runs on a loopback session, fed MTM joint states
and commands by hand, one 1 ms tick at a time. Tolerance: exact (stiffness in [N/m]).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np

from hal.crtk import codec
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.messages import FixtureCommandMsg, encode, vec3
from pvf.node import Node
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session
from services.master.node import MasterService

TIMEOUT_S = 10.0
Q0 = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])
EYE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


Tick = Callable[..., float]


@contextlib.contextmanager
def _master_fed_by_hand(namespace: str) -> Iterator[tuple[MasterService, Tick]]:
    """A real-time master service and ``tick(k, command=None)``: one MTM sample at k ms,
    after the fixture command ``(seq, t_s, stiffness)`` if given (4 mm off the handle);
    it returns the stiffness rendered [N/m]."""
    keys = Keys(namespace=namespace)
    desc = load_arm("mtm")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with Node("master", None, keys, session=session, ordered=True) as node:
            svc = MasterService(node)
            x_d = svc.core.dynamics.terms(Q0, np.zeros(7)).x_m + np.array([0.004, 0.0, 0.0])

            def tick(k: int, command: tuple[int, float, float] | None = None) -> float:
                if command is not None:
                    seq, t_s, stiffness = command
                    msg = FixtureCommandMsg(
                        t_s=t_s, seq=seq, x_d_m=vec3(x_d), projector=EYE,
                        stiffness_n_per_m=stiffness, damping_n_s_per_m=0.0,
                    )  # fmt: skip
                    session.put(keys.pvf.vf_command, encode(msg))
                js = codec.encode_joint_state(k * 1_000_000, desc.joint_names, Q0, np.zeros(7))
                session.put(keys.mtm.measured_js, js)
                assert svc.step(TIMEOUT_S)
                return svc.core.gate.k_rendered

            yield svc, tick


def test_a_command_older_than_the_one_in_hand_is_refused_and_counted():
    with _master_fed_by_hand("test_master_command_order") as (svc, tick):
        tick(1)
        for k in range(2, 19):  # the engine's commands, computed half a tick before
            assert tick(k, (k, k * 1e-3 - 0.5e-3, 500.0)) == 500.0
        assert tick(19, (100, 18.5e-3, 0.0)) == 0.0  # the clutch: k = 0
        rejected = svc.cmd_in.rejected
        assert tick(20, (99, 14.5e-3, 500.0)) == 0.0  # sent before it, delivered after
        assert svc.cmd_in.rejected == rejected + 1 and "not newer" in svc.cmd_in.last_error
        assert tick(21) == 0.0 and svc.cmd_in.rejected == rejected + 1  # counted once
        assert tick(22, (101, 21.5e-3, 500.0)) == 500.0  # a newer one is taken
        for k in range(23, 700):  # fresh commands on; then one 0.6 s old, delivered late
            tick(k, (k, k * 1e-3 - 0.5e-3, 500.0))
        assert tick(700, (99_000, 0.0995, 0.0)) == 500.0  # refused: not newer
        assert "not newer" in svc.cmd_in.last_error and svc.cmd.t_s > 0.69


def test_a_command_stamped_far_ahead_is_refused_and_does_not_lock_the_later_ones_out():
    # Review finding: a command stamped 100 s ahead (a glitch, another clock's: an engine
    # command computed before a clock restart, arriving after it) became the one in hand,
    # and every later command, "not newer" than it, was refused for its whole lead: the
    # fixture off. One stamped ahead of the tick by more than the command timeout is
    # refused itself and counted. Tolerance: exact.
    with _master_fed_by_hand("test_master_command_ahead") as (svc, tick):
        tick(1)
        for k in range(2, 10):
            assert tick(k, (k, k * 1e-3 - 0.5e-3, 500.0)) == 500.0
        rejected = svc.cmd_in.rejected
        tick(10, (10_000, 100.0, 500.0))  # 100 s ahead
        assert svc.cmd_in.rejected == rejected + 1
        assert "ahead of this tick" in svc.cmd_in.last_error
        assert [tick(k, (k, k * 1e-3 - 0.5e-3, 500.0)) for k in range(11, 20)] == [500.0] * 9
