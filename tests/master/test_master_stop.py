"""A master that stops leaves the MTM with gravity compensation only.

The arm holds its last effort until its watchdog (30 ms): a last torque with the fixture in
it would give the hand energy that no meter accounts (review finding). The master service
is served on a loopback session by ``pvf.service.serve`` in a thread, fed MTM joint states
by hand; waits are on conditions with timeouts.
"""

from __future__ import annotations

import threading

import numpy as np

from hal.crtk import codec
from hal.models.description import load_arm
from pvf.keys import Keys
from pvf.messages import FixtureCommandMsg, encode, vec3
from pvf.node import Node
from pvf.service import serve
from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session, wait_until
from services.master.node import MasterService

TIMEOUT_S = 10.0
Q0 = np.array([0.0, 0.3, -0.1, 0.0, 0.5, 0.0, 0.0])


def test_a_stopped_master_sends_gravity_compensation_last() -> None:
    keys = Keys(namespace="test_master_stop")
    desc = load_arm("mtm")
    torques: list[codec.JointStateData] = []
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        sub = session.declare_subscriber(
            keys.mtm.servo_jf,
            lambda s: torques.append(codec.decode_joint_state(s.payload.to_bytes())),
        )
        with Node("master", None, keys, session=session) as node:
            svc = MasterService(node)
            stop = threading.Event()
            th = threading.Thread(target=serve, args=(node, svc, stop), kwargs={"wait_s": 0.01})
            th.start()
            try:
                x = svc.core.dynamics.terms(Q0, np.zeros(7)).x_m
                k = 0

                def tick() -> bool:  # one MTM sample, once its torque is out
                    nonlocal k
                    k += 1
                    js = codec.encode_joint_state(k * 1_000_000, desc.joint_names, Q0, np.zeros(7))
                    session.put(keys.mtm.measured_js, js)
                    assert wait_until(lambda: len(torques) >= k, TIMEOUT_S)
                    return svc.cmd is not None

                tick()
                # A fixture 4 mm off the handle, stamped after the master's first tick (it
                # renders no command computed before it ran): the tick torques carry it.
                cmd = FixtureCommandMsg(
                    t_s=0.0015, seq=0, x_d_m=vec3(x + np.array([0.004, 0.0, 0.0])),
                    projector=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                    stiffness_n_per_m=500.0, damping_n_s_per_m=0.0,
                )  # fmt: skip
                session.put(keys.pvf.vf_command, encode(cmd))
                assert wait_until(tick, TIMEOUT_S)
                tick()
            finally:
                stop.set()
                th.join(TIMEOUT_S)
            assert wait_until(lambda: len(torques) == k + 1, TIMEOUT_S)  # k ticks, then the last
        sub.undeclare()
    g = svc.core.dynamics.terms(Q0, np.zeros(7)).g
    gravity = np.clip(g, -np.array(desc.ftmax), desc.ftmax)
    last = torques[-1]
    assert last.stamp_ns > torques[-2].stamp_ns  # newer than the last tick's, so it is taken
    assert np.abs(torques[-2].effort - gravity).max() > 1e-3  # the fixture was in it [N m]
    assert np.allclose(last.effort, gravity, atol=1e-12)  # and is not in the last one


def test_the_stop_torque_answers_the_last_sample_served_not_one_held_back() -> None:
    # Review finding: stopping while the stamp gate held a sample stamped 12 ms ahead
    # stamped the gravity torque after that sample, and the simulator rejects commands
    # stamped after its tick: the arm kept the fixture torque until its watchdog.
    keys = Keys(namespace="test_master_stop_held")
    desc = load_arm("mtm")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        stamps: list[int] = []
        sub = session.declare_subscriber(
            keys.mtm.servo_jf,
            lambda s: stamps.append(codec.decode_joint_state(s.payload.to_bytes()).stamp_ns),
        )
        with Node("master", None, keys, session=session, ordered=True) as node:
            master = MasterService(node)
            served = []
            for ms in (1, 2, 3, 4, 5, 17):
                js = codec.encode_joint_state(ms * 1_000_000, desc.joint_names, Q0, np.zeros(7))
                session.put(keys.mtm.measured_js, js)
                served.append(master.step(TIMEOUT_S))
            master.on_stop()
            assert wait_until(lambda: len(stamps) == 6, TIMEOUT_S)
        sub.undeclare()
    assert served == [True] * 5 + [False]  # 17 ms: held by the gate
    assert stamps[-1] == 5_000_000 + 1000  # the stop torque: 1 µs after the last served
