"""Zenoh session plumbing: settings validation, LatestSample, loopback pub/sub (seed 401).

Integration tests use one loopback router and client sessions on an explicit free port,
multicast and gossip scouting off, and wait on conditions with 5 s timeouts (typical: ms).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from hal.crtk import codec
from pvf.keys import Keys
from pvf.zenoh_session import (
    LatestSample,
    ReceivedSample,
    SessionError,
    TlsSettings,
    ZenohSettings,
    build_config,
    declare_alive_token,
    declare_control_publisher,
    free_loopback_port,
    has_matching_subscribers,
    loopback_client_settings,
    loopback_router,
    open_session,
    parse_endpoint,
    subscribe_latest,
    wait_until,
)

TIMEOUT_S = 5.0


def _sample(i: int) -> ReceivedSample:
    return ReceivedSample("k", bytes([i % 256]), None, i)


# ------------------------------------------------------------------ settings


def test_endpoint_parsing() -> None:
    assert parse_endpoint("tcp/127.0.0.1:7447").is_loopback
    assert parse_endpoint("udp/[::1]:7447").host == "::1"
    assert parse_endpoint("tls/localhost:7447").is_loopback
    assert not parse_endpoint("tcp/10.0.0.2:7447").is_loopback
    assert parse_endpoint("tcp/0.0.0.0:7447").is_unspecified
    for bad in (
        "",
        "127.0.0.1:7447",
        "quic/127.0.0.1:7447",
        "tcp/127.0.0.1",
        "tcp/[zz]:1",
        "tcp/127.0.0.1:70000",
        "tcp/127.0.0.1:7447#iface=lo",
        " tcp/127.0.0.1:7447",
    ):
        with pytest.raises(ValueError, match=r"valid|IPv6|range"):
            parse_endpoint(bad)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "client"},  # no router to connect to, multicast off
        {"mode": "client", "connect": ("tcp/127.0.0.1:7447",), "listen": ("tcp/127.0.0.1:0",)},
        {"mode": "peer", "connect": ("tcp/127.0.0.1:7447",)},  # a peer that does not listen
        {"mode": "router"},
        {"mode": "client", "connect": ("tcp/127.0.0.1:0",)},
        {"mode": "client", "connect": ("tcp/0.0.0.0:7447",)},
        {"mode": "client", "connect": ("",)},
        {"mode": "client", "connect": ("tcp/10.1.2.3:7447",), "loopback_only": True},
        # Plain TCP/UDP beyond loopback: any peer there could publish commands (SPEC §8).
        {"mode": "client", "connect": ("tcp/10.1.2.3:7447",)},
        {"mode": "router", "listen": ("tcp/0.0.0.0:7447",)},
        {"mode": "peer", "listen": ("udp/192.168.1.5:7447",)},
        {"mode": "client", "connect": ("tcp/robot-host.lab:7447",)},
        {"mode": "client", "connect": ("tls/127.0.0.1:7447",)},  # TLS without certificates
        {"mode": "bridge", "connect": ("tcp/127.0.0.1:7447",)},
        {"mode": "client", "connect": ("tcp/127.0.0.1:7447",), "unknown": 1},
    ],
)
def test_invalid_settings_are_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        ZenohSettings(**kwargs)  # type: ignore[arg-type]


def test_config_has_multicast_off_and_explicit_endpoints() -> None:
    s = loopback_client_settings(7447)
    assert s.config_entries() == {
        "mode": "client",
        "connect/endpoints": ["tcp/127.0.0.1:7447"],
        "listen/endpoints": [],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }
    assert not ZenohSettings(mode="peer", listen=("tcp/127.0.0.1:0",)).multicast_scouting
    # Gossip off by default too, as the CLI's sessions build them (deploy/README.md asks it:
    # a loopback locator gossiped to another host names a process there).
    from pvf.cli.common import client_settings, router_settings

    for built in (client_settings("tcp/127.0.0.1:7447"), router_settings("tcp/127.0.0.1:7447")):
        assert built.config_entries()["scouting/gossip/enabled"] is False
    config = build_config(s)
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'


def test_tls_settings_map_to_zenoh_config(tmp_path: Path) -> None:
    files = {n: tmp_path / f"{n}.pem" for n in ("ca", "cert", "key")}
    for f in files.values():
        f.write_text("-----BEGIN PLACEHOLDER-----\n")
    tls = TlsSettings(
        root_ca_certificate=files["ca"],
        listen_certificate=files["cert"],
        listen_private_key=files["key"],
        connect_certificate=files["cert"],
        connect_private_key=files["key"],
    )
    s = ZenohSettings(mode="router", listen=("tls/127.0.0.1:7447",), tls=tls)
    entries = s.config_entries()
    assert entries["transport/link/tls/root_ca_certificate"] == str(files["ca"])
    assert entries["transport/link/tls/enable_mtls"] is True
    build_config(s)  # zenoh accepts every entry
    # Across hosts only over TLS (the settings are checked, nothing is dialled here).
    remote = ZenohSettings(mode="client", connect=("tls/robot-host.lab:7448",), tls=tls)
    assert remote.config_entries()["connect/endpoints"] == ["tls/robot-host.lab:7448"]
    with pytest.raises(ValidationError):
        ZenohSettings(
            mode="router",
            listen=("tls/127.0.0.1:7447",),
            tls=TlsSettings(root_ca_certificate=files["ca"]),
        )
    with pytest.raises(ValidationError):
        TlsSettings(root_ca_certificate=tmp_path / "missing.pem")


# ------------------------------------------------------------------ LatestSample, wait_until


@seed(401)
@settings(max_examples=50, deadline=None, derandomize=True)
@given(st.integers(1, 50))
def test_latest_sample_keeps_only_the_newest(n: int) -> None:
    latest = LatestSample()
    assert latest.take() is None
    for i in range(n):
        latest.put(_sample(i))
    assert (latest.received, latest.overwritten) == (n, n - 1)
    item = latest.take()
    assert item is not None
    assert item.received_ns == n - 1
    assert latest.take() is None
    latest.put(_sample(n))
    assert latest.overwritten == n - 1  # the slot was empty: nothing overwritten


def test_latest_sample_counts_under_a_concurrent_producer() -> None:
    latest, n, taken = LatestSample(), 20_000, []

    def produce() -> None:
        for i in range(n):
            latest.put(_sample(i))

    producer = threading.Thread(target=produce)
    producer.start()
    while producer.is_alive() or latest.received < n:
        item = latest.take()
        if item is not None:
            taken.append(item.received_ns)
    producer.join()
    last = latest.take()
    taken += [] if last is None else [last.received_ns]
    assert latest.received == n
    assert latest.overwritten + len(taken) == n  # every sample was taken or overwritten
    assert taken == sorted(taken)
    assert taken[-1] == n - 1


def test_wait_take_and_wait_until() -> None:
    latest = LatestSample()
    assert latest.wait_take(0.01) is None
    timer = threading.Timer(0.01, latest.put, args=(_sample(7),))
    timer.start()
    item = latest.wait_take(TIMEOUT_S)
    timer.join()
    assert item is not None
    assert item.received_ns == 7
    assert wait_until(lambda: True, 0.0)
    assert not wait_until(lambda: False, 0.01)


# ------------------------------------------------------------------ loopback integration


@pytest.mark.integration
def test_pub_sub_round_trip_over_loopback_router() -> None:
    keys = Keys(namespace="test401")
    port = free_loopback_port()
    settings_ = loopback_client_settings(port)
    with loopback_router(port), open_session(settings_) as a, open_session(settings_) as b:
        # b: "slave" echoes servo_jp back as measured_js; its control thread is this loop.
        cmd_sub, cmd = subscribe_latest(b, keys.psm.servo_jp)
        js_sub, js = subscribe_latest(a, keys.psm.measured_js)
        cmd_pub = declare_control_publisher(a, keys.psm.servo_jp)
        js_pub = declare_control_publisher(b, keys.psm.measured_js)
        assert cmd_pub.priority == zenoh.Priority.REAL_TIME
        assert cmd_pub.congestion_control == zenoh.CongestionControl.DROP
        assert wait_until(lambda: has_matching_subscribers(cmd_pub), TIMEOUT_S)
        assert wait_until(lambda: has_matching_subscribers(js_pub), TIMEOUT_S)

        q = np.array([0.1, -0.2, 0.15, 0.0, 0.3, -0.1])
        cmd_pub.put(codec.encode_joint_state(1_000, [], q))
        assert wait_until(lambda: cmd.received >= 1, TIMEOUT_S)
        got = cmd.take()
        assert got is not None
        assert got.key_expr == "test401/PSM1/servo_jp"
        servo = codec.decode_joint_state(got.payload)
        js_pub.put(
            codec.encode_joint_state(2_000, [f"j{i}" for i in range(6)], servo.position),
            attachment=b"seq-1",
        )
        assert wait_until(lambda: js.received >= 1, TIMEOUT_S)
        echo = js.take()
        assert echo is not None
        assert echo.attachment == b"seq-1"
        measured = codec.decode_joint_state(echo.payload)
        np.testing.assert_array_equal(measured.position, q)
        assert measured.stamp_ns == 2_000
        cmd_sub.undeclare()
        js_sub.undeclare()
    assert a.is_closed()
    assert b.is_closed()


@pytest.mark.integration
def test_liveliness_tokens_appear_and_vanish() -> None:
    keys = Keys(namespace="test402")
    port = free_loopback_port()
    events: list[tuple[str, zenoh.SampleKind]] = []
    lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:  # no zenoh calls in here
        with lock:
            events.append((str(sample.key_expr), sample.kind))

    with loopback_router(port), open_session(loopback_client_settings(port)) as watcher:
        watcher.liveliness().declare_subscriber(keys.alive_all, on_token, history=True)
        with open_session(loopback_client_settings(port)) as service:
            token = declare_alive_token(service, keys, "vf_engine")
            assert wait_until(lambda: len(events) >= 1, TIMEOUT_S)
            token.undeclare()
            assert wait_until(lambda: len(events) >= 2, TIMEOUT_S)
    assert events[:2] == [
        ("test402/pvf/alive/vf_engine", zenoh.SampleKind.PUT),
        ("test402/pvf/alive/vf_engine", zenoh.SampleKind.DELETE),
    ]


@pytest.mark.integration
def test_client_without_router_fails_with_typed_error() -> None:
    with (
        pytest.raises(SessionError, match="client"),
        open_session(loopback_client_settings(free_loopback_port())),
    ):
        pass
