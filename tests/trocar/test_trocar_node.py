"""`pvf tare` against a running trocar service: refused while the tool presses the tissue,
taken once it is lifted.

The trocar service on a loopback router session, fed raw wrenches (noise-free, stamped
1 ms apart) by a thread that steps it; the CLI talks to it over Zenoh like an operator.
Waits are on conditions with timeouts, never sleeps.
"""

from __future__ import annotations

import threading

import numpy as np
from typer.testing import CliRunner

from hal.crtk import codec
from pvf.cli.main import app
from pvf.keys import Keys
from pvf.node import Node
from pvf.zenoh_session import (
    free_loopback_port,
    loopback_router_settings,
    open_session,
    wait_until,
)
from services.trocar_sensor.node import TrocarService

TIMEOUT_S = 20.0


def test_pvf_tare_is_refused_in_contact_and_taken_after_lift_off() -> None:
    port = free_loopback_port()
    keys = Keys()
    force = np.array([0.0, 0.0, 0.0])  # the tissue force on the tool [N], set by the test
    with open_session(loopback_router_settings(port)) as session:
        with Node("trocar_sensor", None, keys, session=session, ordered=True) as node:
            svc = TrocarService(node)
            node.announce()
            stop = threading.Event()

            def feed() -> None:
                k = 0
                while not stop.is_set():
                    k += 1
                    payload = codec.encode_wrench(k * 1_000_000, force.copy(), np.zeros(3))
                    session.put(keys.trocar.measured_cf, payload)
                    svc.step(1.0)

            th = threading.Thread(target=feed, daemon=True)
            th.start()
            cli = CliRunner()
            endpoint = f"tcp/127.0.0.1:{port}"
            try:
                # The start-up tare over, on a 0 N sensor:
                assert wait_until(lambda: svc.last_t > 0.0 and not svc.core.taring, 10.0)
                force[2] = 2.0  # pressing: contact
                assert wait_until(lambda: svc.core.in_contact, TIMEOUT_S)
                res = cli.invoke(app, ["tare", "--connect", endpoint, "--timeout", "1"])
                assert res.exit_code != 0
                assert "refused the tare: the tool is in contact" in res.output
                assert svc.tares_refused >= 1
                assert np.array_equal(svc.core.bias_n, np.zeros(3))  # nothing learnt
                force[2] = 0.0  # lifted
                assert wait_until(lambda: not svc.core.in_contact, TIMEOUT_S)
                res = cli.invoke(app, ["tare", "--connect", endpoint, "--timeout", "10"])
                assert res.exit_code == 0, res.output
                assert "trocar: taring" in res.output
            finally:
                stop.set()
                th.join(TIMEOUT_S)
