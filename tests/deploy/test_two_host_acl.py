"""The two-host example's robot-side router config (deploy/examples/zenohd-robot.json5),
run as is on loopback (addresses and certificate paths rewritten): mutual TLS refuses a
peer without a lab certificate, and the access-control list lets the console's
certificate publish only console topics and declare only its services' tokens.

The router is a zenoh-python router session opened from the same json5 file, standing
in for zenohd (same zenoh core). Needs the ``openssl`` command for test certificates.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh

from pvf.zenoh_session import free_loopback_port, wait_until

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "deploy" / "examples" / "zenohd-robot.json5"
NO_SCOUTING = {"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command"),
]


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


EC_KEY = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")


def _ca(d: Path, name: str) -> None:
    _openssl("req", "-x509", *EC_KEY, "-keyout", f"{name}.key", "-out", f"{name}.pem",
             "-days", "1", "-subj", f"/CN={name}", cwd=d)  # fmt: skip


def _issue(d: Path, name: str, cn: str, ca: str, san: str) -> None:
    _openssl("req", *EC_KEY, "-keyout", f"{name}.key", "-out", f"{name}.csr",
             "-subj", f"/CN={cn}", cwd=d)  # fmt: skip
    ext = f"subjectAltName={san}\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth"
    (d / f"{name}.ext").write_text(ext)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "1",
             "-extfile", f"{name}.ext", cwd=d)  # fmt: skip


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("tls")
    _ca(d, "ca")
    _ca(d, "rogue-ca")
    _issue(d, "robot-host", "robot-host.lab", "ca", "DNS:localhost,IP:127.0.0.1")
    _issue(d, "pvf-console", "pvf-console.lab", "ca", "DNS:pvf-console.lab")
    _issue(d, "rogue", "pvf-console.lab", "rogue-ca", "DNS:pvf-console.lab")  # right name
    return d


def _robot_config(certs: Path, sim_port: int, tls_port: int) -> Path:
    text = EXAMPLE.read_text()
    for old, new in (
        ("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{sim_port}"),
        ("tls/192.168.10.1:7448", f"tls/127.0.0.1:{tls_port}"),
        ("/etc/pvf/tls", str(certs)),
    ):
        assert old in text, f"{EXAMPLE.name} no longer contains {old!r}"
        text = text.replace(old, new)
    path = certs / f"robot-{tls_port}.json5"
    path.write_text(text)
    return path


def _open(d: dict) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps({**NO_SCOUTING, **d})))


def _tls_client(certs: Path, port: int, cert: str | None) -> zenoh.Session:
    tls: dict[str, object] = {
        "root_ca_certificate": str(certs / "ca.pem"),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }
    if cert is not None:
        tls |= {
            "connect_certificate": str(certs / f"{cert}.pem"),
            "connect_private_key": str(certs / f"{cert}.key"),
        }
    return _open(
        {
            "mode": "client",
            "connect": {"endpoints": [f"tls/localhost:{port}"]},
            "transport": {"link": {"tls": tls}},
        }
    )


def test_robot_gateway_admits_only_the_console_and_only_its_topics(certs: Path) -> None:
    sim_port, tls_port = free_loopback_port(), free_loopback_port()
    seen: set[str] = set()
    tokens: set[str] = set()
    with (
        _open({"mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{sim_port}"]}}),
        zenoh.open(zenoh.Config.from_file(str(_robot_config(certs, sim_port, tls_port)))),
        _open({"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{sim_port}"]}}) as w,
    ):
        w.declare_subscriber("**", lambda s: seen.add(str(s.key_expr)))
        w.liveliness().declare_subscriber(
            "pvf/alive/*", lambda s: tokens.add(str(s.key_expr)), history=True
        )
        for cert in (None, "rogue"):  # no certificate; the right name from another CA
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                _tls_client(certs, tls_port, cert).close()
        with _tls_client(certs, tls_port, "pvf-console") as console:
            # Forbidden first, allowed last: once the allowed one arrives, the forbidden
            # ones (same session, same link, in order) would have too.
            spoof = console.liveliness().declare_token("pvf/alive/slave")
            mine = console.liveliness().declare_token("pvf/alive/master")
            forbidden = ("PSM1/servo_jp", "PSM1/measured_js", "pvf/trocar/tare", "pvf/sim/tick")

            def cycle() -> bool:
                for key in (*forbidden, "MTMR/servo_jf"):
                    console.put(key, b"\x00")
                return "MTMR/servo_jf" in seen

            assert wait_until(cycle, timeout_s=10.0, poll_s=0.05), seen
            assert wait_until(lambda: "pvf/alive/master" in tokens, timeout_s=10.0), tokens
            spoof.undeclare()
            mine.undeclare()
    assert seen & set(forbidden) == set(), seen
    assert "pvf/alive/slave" not in tokens, tokens
