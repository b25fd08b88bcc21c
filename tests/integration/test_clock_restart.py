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
