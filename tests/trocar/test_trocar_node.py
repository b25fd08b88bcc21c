"""`pvf tare` against a running trocar service: refused while the tool presses the tissue,
taken once it is lifted, aborted (the old bias kept) when the tool touches during it.

The trocar service on a loopback router session, fed raw wrenches (noise-free, stamped
1 ms apart) by a thread that steps it; the CLI talks to it over Zenoh like an operator.
Waits are on conditions with timeouts, never sleeps.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh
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
from services.trocar_sensor.config import TrocarConfig
from services.trocar_sensor.node import TrocarService

TIMEOUT_S = 20.0


def test_pvf_tare_is_refused_in_contact_taken_after_lift_off_aborted_on_a_touch() -> None:
    port = free_loopback_port()
    keys = Keys()
    force = np.array([0.0, 0.0, 0.0])  # the tissue force on the tool [N], set by the test
    with open_session(loopback_router_settings(port)) as session:
        with Node("trocar_sensor", None, keys, session=session, ordered=True) as node:
            svc = TrocarService(node)
            node.announce()
            stop = threading.Event()
            touch_in_tare = threading.Event()  # the feed presses 50 ms into a tare

            def feed() -> None:
                k = taring = 0
                while not stop.is_set():
                    k += 1
                    taring = taring + 1 if touch_in_tare.is_set() and svc.core.taring else 0
                    if taring > 50:
                        force[2] = 2.0
                    payload = codec.encode_wrench(
                        k * 1_000_000, force.copy(), np.zeros(3), frame_id="PSM1"
                    )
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
                assert "refused the tare: the tool is in or near contact" in res.output
                assert svc.core.tares_refused >= 1
                assert np.array_equal(svc.core.bias_n, np.zeros(3))  # nothing learnt
                force[2] = 0.0  # lifted
                assert wait_until(lambda: not svc.core.in_contact, TIMEOUT_S)
                res = cli.invoke(app, ["tare", "--connect", endpoint, "--timeout", "10"])
                assert res.exit_code == 0, res.output
                assert "trocar: tared" in res.output
                # A touch during the tare: aborted, and the bias learnt before stays.
                bias = svc.core.bias_n
                touch_in_tare.set()
                res = cli.invoke(app, ["tare", "--connect", endpoint, "--timeout", "10"])
                assert res.exit_code != 0
                assert "aborted the tare" in res.output, res.output
                assert svc.core.tares_aborted == 1
                assert np.array_equal(svc.core.bias_n, bias)
                assert wait_until(lambda: svc.core.in_contact, TIMEOUT_S)  # 2 N is seen
            finally:
                stop.set()
                th.join(TIMEOUT_S)


@dataclass
class Served:
    """A trocar service on a loopback router session, fed by hand (see :func:`served`)."""

    session: zenoh.Session
    node: Node
    svc: TrocarService
    keys: Keys
    states: list  # TrocarState, as published

    def put(self, k: int, fz: float, frame: str = "PSM1") -> None:
        """One raw wrench of fz [N] along z, stamped k ms, in ``frame``; then served."""
        f = np.array([0.0, 0.0, fz])
        payload = codec.encode_wrench(k * 1_000_000, f, np.zeros(3), frame_id=frame)
        self.session.put(self.keys.trocar.measured_cf, payload)
        assert self.svc.step(TIMEOUT_S)

    def state_at(self, t_s: float):  # type: ignore[no-untyped-def]
        """The state published at ``t_s`` [s], once it has arrived."""
        assert wait_until(lambda: any(s.t_s == t_s for s in self.states), TIMEOUT_S)
        return next(s for s in self.states if s.t_s == t_s)


@contextmanager
def served(config: TrocarConfig | None = None) -> Iterator[Served]:
    from pvf.messages import TrocarState, decode

    keys = Keys()
    states: list = []
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        sub = session.declare_subscriber(
            keys.pvf.trocar_state,
            lambda s: states.append(decode(TrocarState, s.payload.to_bytes())),
        )
        try:
            with Node("trocar_sensor", None, keys, session=session, ordered=True) as node:
                yield Served(session, node, TrocarService(node, config), keys, states)
        finally:
            sub.undeclare()


def test_a_rejected_sample_on_a_state_tick_holds_the_last_state_with_its_own_time() -> None:
    # The reviewer's case: a 60 N sample (beyond max_force_n) while pressing 2 N was
    # published as a fresh "no contact", which the engine read as a lift-off (and, in pose
    # mode, a new contact start that cleared the pose points).
    with served() as t:
        for k in range(1, 500):  # the start-up tare (200 ms), then pressing 2 N
            t.put(k, 0.0 if k <= 200 else 2.0)
        assert t.svc.core.in_contact
        t.put(500, 60.0)  # a state tick (500 ms), rejected by the core
        at = t.state_at(0.5)
    assert at.contact and at.norm_n > 1.9  # the last accepted output, held
    assert at.sample_t_s == pytest.approx(0.499, abs=1e-12)  # its own time: watchdogs age it
    assert at.rejected >= 1 and "beyond max_force_n" in at.last_error


def test_a_wrench_in_another_frame_is_rejected_counted_and_holds_the_state() -> None:
    # Review finding: the frame_id of the raw wrench was never looked at; a sensor
    # publishing in its own frame would have steered the engine's contact direction.
    with served() as t:
        for k in range(1, 501):  # the start-up tare (200 ms), then 2 N in a wrong frame
            t.put(k, 0.0 if k <= 200 else 2.0, "PSM1" if k <= 200 else "ati_sensor")
        at = t.state_at(0.5)
        svc = t.svc
    assert svc.core.wrong_frame == 300 and "expected 'PSM1'" in svc.last_error
    assert not at.contact and at.rejected >= 300  # 2 N never seen; every sample counted
    assert at.sample_t_s == pytest.approx(0.2, abs=1e-12)  # the last accepted sample's time
    assert at.wrong_frame == 300 and "expected 'PSM1'" in at.last_error  # said on the wire


def test_a_sensor_never_in_the_right_frame_reads_as_stale_not_as_fresh_no_contact() -> None:
    # Diff review: with every sample rejected, the held "nothing" was stamped with each
    # sample's own time, so the engine's watchdog never aged it: fresh "no contact".
    with served() as t:
        for k in range(1, 101):  # 5 N, always in the sensor's own frame
            t.put(k, 5.0, "ati")
        at = t.state_at(0.1)
    assert at.sample_t_s == pytest.approx(0.001, abs=1e-12)  # as old as the first sample
    assert not at.contact and at.wrong_frame == 100


def test_a_trocar_configured_without_a_frame_accepts_any() -> None:
    with served(TrocarConfig(frame_id=None)) as t:
        for k in range(1, 301):  # the start-up tare at 0 N, then 2 N in any frame
            t.put(k, 0.0 if k <= 200 else 2.0, "ati")
        svc = t.svc
    assert svc.core.wrong_frame == 0 and svc.core.in_contact


def test_a_long_frame_name_and_a_bad_tare_payload_are_named_not_fatal() -> None:
    # Diff review: a 600-character frame_id went into last_error, beyond its 512-character
    # limit, and the state's validation error ended the service; undecodable payloads
    # were counted but never named.
    with served() as t:
        for k in range(1, 11):
            t.put(k, 0.0, "x" * 600)  # served, not raised
        assert "expected 'PSM1'" in t.state_at(0.005).last_error
        t.session.put(t.keys.pvf.trocar_tare, b"tare!")
        k = [10]

        def served_until(total: int) -> bool:  # one valid sample; the inboxes read as it serves
            k[0] += 1
            t.put(k[0], 0.0)
            return t.node.input_health().rejected == total

        assert wait_until(lambda: served_until(1), TIMEOUT_S)
        assert t.svc.last_error.startswith(t.keys.pvf.trocar_tare)
        # A bad raw wrench after it is named as such, not as the old tare error.
        t.session.put(t.keys.trocar.measured_cf, b"not CDR")
        assert wait_until(lambda: served_until(2), TIMEOUT_S)
        assert t.svc.last_error.startswith(t.keys.trocar.measured_cf), t.svc.last_error


def test_a_wrong_frame_sample_restarts_the_contact_debounce() -> None:
    # Diff review: rejected by the service, not the core, a wrong-frame sample did not
    # restart the debounce, so a contact pending across a run of them was confirmed by
    # time alone (the core's own rule: by consecutive valid samples). The core now checks
    # the frame itself.
    with served(TrocarConfig(debounce_s=0.01, cutoff_hz=500.0)) as t:
        for k in range(1, 201):  # the start-up tare at 0 N
            t.put(k, 0.0)
        t.put(201, 2.0)  # contact pending
        for k in range(202, 215):  # 13 ms of wrong-frame samples
            t.put(k, 2.0, "ati")
        t.put(215, 2.0)  # one valid sample: 14 ms after the first, but not 10 ms of valid
        assert not t.svc.core.in_contact
        for k in range(216, 228):
            t.put(k, 2.0)
        assert t.svc.core.in_contact  # confirmed by consecutive valid samples


def test_a_restarted_trocar_says_it_is_untared_and_reports_no_contact_until_tared() -> None:
    # Review finding: a restarted service (the compose script's $PVF_RESTARTS) tared at
    # start, in tissue; now it does not, and its state says why it reports no contact.
    with served(TrocarConfig(restarted=True)) as t:
        for k in range(1, 300):
            t.put(k, 2.3)  # pressing (2 N of tissue on a 0.3 N bias)
        pressing = _state_near(t, 0.295)
        assert t.svc.core.tare()  # the operator's `pvf tare`, the tool lifted
        for k in range(300, 520):
            t.put(k, 0.3)
        for k in range(520, 600):
            t.put(k, 2.3)
        tared = _state_near(t, 0.595)
    assert pressing.untared and not pressing.contact and pressing.tares_taken == 0
    assert not tared.untared and tared.contact and tared.tares_taken == 1


def _state_near(t: Served, t_s: float):  # type: ignore[no-untyped-def]
    """The newest state published at or before ``t_s`` [s] (within 1 µs), once it came."""
    assert wait_until(lambda: any(s.t_s <= t_s + 1e-6 for s in t.states), TIMEOUT_S)
    assert wait_until(lambda: t.states[-1].t_s >= t_s - 0.006, TIMEOUT_S)
    return max((s for s in t.states if s.t_s <= t_s + 1e-6), key=lambda s: s.t_s)
