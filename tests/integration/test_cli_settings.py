"""Where the CLI's client sessions connect: --connect, $PVF_ZENOH, $PVF_ZENOH_CONFIG."""

from __future__ import annotations

from pathlib import Path

import pytest

from pvf.cli.common import client_settings, zenoh_reason


def test_an_explicit_connect_names_the_endpoints_even_with_a_config_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    # Review finding: $PVF_ZENOH_CONFIG silently replaced --connect, and the error then
    # named an endpoint that was not the one tried.
    cfg = tmp_path / "zenoh.yaml"
    cfg.write_text("mode: client\nconnect: [tcp/127.0.0.1:17111]\nscouting_delay_ms: 0\n")
    monkeypatch.setenv("PVF_ZENOH_CONFIG", str(cfg))
    assert client_settings(None).connect == ("tcp/127.0.0.1:17111",)
    s = client_settings("tcp/127.0.0.1:17222")
    assert s.connect == ("tcp/127.0.0.1:17222",) and s.scouting_delay_ms == 0
    monkeypatch.delenv("PVF_ZENOH_CONFIG")
    monkeypatch.setenv("PVF_ZENOH", "tcp/127.0.0.1:17333")
    assert client_settings(None).connect == ("tcp/127.0.0.1:17333",)


def test_zenoh_errors_lose_their_rust_source_location():
    exc = RuntimeError(
        "Unable to connect to any of [Single(tcp/127.0.0.1:17999)]! at "
        "/root/.cargo/git/checkouts/zenoh/src/net/runtime/orchestrator.rs:447."
    )
    assert zenoh_reason(exc) == "Unable to connect to any of [Single(tcp/127.0.0.1:17999)]"


@pytest.mark.parametrize("restarts", ["0", "2"])
def test_a_supervisor_restart_reaches_the_engine_the_slave_and_the_trocar(
    restarts: str, monkeypatch: pytest.MonkeyPatch
):
    # Diff review: the wiring from $PVF_RESTARTS (set by the compose script) to the
    # services' `restarted` flags was tested nowhere.
    from typer.testing import CliRunner

    import pvf.cli.services as services
    from pvf.cli.main import app

    served: dict[str, object] = {}

    def capture(service, cfg, *args) -> None:  # type: ignore[no-untyped-def]
        served[service.NAME] = cfg

    monkeypatch.setattr(services, "_serve_with", capture)
    monkeypatch.setenv("PVF_RESTARTS", restarts)
    vf = CliRunner().invoke(app, ["vf"])
    slave = CliRunner().invoke(app, ["slave", "--scenario", "default"])
    trocar = CliRunner().invoke(app, ["trocar"])
    assert vf.exit_code == 0 and slave.exit_code == 0, vf.output + slave.output
    assert trocar.exit_code == 0, trocar.output
    # (review finding: a restarted trocar tared at start, learning a tissue force as bias)
    assert served["trocar_sensor"].restarted is (restarts != "0")  # type: ignore[attr-defined]
    assert ("no contact is reported" in trocar.output) is (restarts != "0")
    again = restarts != "0"
    assert served["vf_engine"].restarted is again  # type: ignore[attr-defined]
    assert served["slave"].restarted is again  # type: ignore[attr-defined]
    assert ("starts at 2 mJ" in vf.output) is again  # ε: a restart is given nothing
    assert ("the PSM holds until the clutch pedal" in slave.output) is again


@pytest.mark.parametrize(
    ("verb", "text", "expected"),
    [
        ("master", "mass_kg: 50\n", "mass_kg: Input should be less than or equal to 20 "
         "(got 50; valid: (0.05, 20])"),
        ("vf", "engine:\n  k_max_n_per_m: -1\n", "engine.k_max_n_per_m: Input should be "
         "greater than 0 (got -1; valid: (0, 2000])"),
    ],
)  # fmt: skip
def test_a_bad_config_file_names_itself_the_field_the_value_and_the_range(
    tmp_path: Path, verb: str, text: str, expected: str
) -> None:
    # Review finding: the message named the field and one bound, not the file, the value
    # given or the valid range.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    res = CliRunner().invoke(app, [verb, "--config", str(bad)])
    assert res.exit_code == 2
    assert f"error: invalid configuration {bad}: {expected}" in res.output, res.output


@pytest.mark.parametrize("verb", ["router", "sim"])
def test_a_port_already_taken_is_one_line_without_rust_source_locations(verb: str) -> None:
    # Review finding: `pvf sim` and `pvf router` printed Zenoh's own message, with two
    # Rust source paths in it.
    from typer.testing import CliRunner

    from pvf.cli.main import app
    from pvf.zenoh_session import free_loopback_port, loopback_router_settings, open_session

    port = free_loopback_port()
    with open_session(loopback_router_settings(port)):
        endpoint = f"tcp/127.0.0.1:{port}"
        res = CliRunner().invoke(app, [verb, "--listen", endpoint])
    assert res.exit_code == 2
    assert f"error: cannot listen on {endpoint}:" in res.output, res.output
    assert "Address already in use" in res.output and ".rs:" not in res.output


@pytest.mark.parametrize(
    "args",
    [
        ["sim", "--listen", "tcp/0.0.0.0:7447", "--duration", "0.1"],
        ["router", "--listen", "tcp/192.168.77.5:7447"],
        ["status", "--connect", "tcp/10.1.2.3:7447"],
        ["mode", "pose", "--connect", "tcp/10.1.2.3:7447"],
        ["up", "--set", "HOST=192.168.77.5", "--check"],
    ],
)
def test_plain_tcp_beyond_loopback_is_refused_before_anything_opens(args: list[str]) -> None:
    # Review finding: these were taken as given (`pvf up --check` printed the plan), so
    # the simulator could be an open, unauthenticated router on the network (SPEC §8:
    # no unauthenticated peer may publish commands). Nothing is dialled or bound here.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "beyond loopback lets any peer on the network publish commands" in res.output
    assert "Traceback" not in res.output


def test_an_operator_verb_with_a_router_config_says_it_needs_a_client(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Review finding: it opened a listening router, then said "no passive-vf service
    # answers at  (namespace '')", naming no endpoint.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    config = tmp_path / "router.yaml"
    config.write_text('mode: router\nlisten: ["tcp/127.0.0.1:0"]\n')
    monkeypatch.setenv("PVF_ZENOH_CONFIG", str(config))
    res = CliRunner().invoke(app, ["status"])
    assert res.exit_code == 2, res.output
    assert "mode 'router'" in res.output and "mode 'client' with connect endpoints" in res.output


def test_the_slave_refuses_to_start_without_a_registration(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Review finding: with neither --scenario nor a rotation in the config, the slave took
    # the identity for the master-to-slave registration (on a dVRK, the PSM then moves in
    # directions unrelated to the camera view).
    from typer.testing import CliRunner

    import pvf.cli.services as services
    from pvf.cli.main import app

    served: list[object] = []
    monkeypatch.setattr(services, "_serve_with", lambda service, cfg, *a: served.append(cfg))
    bare = CliRunner().invoke(app, ["slave"])
    assert bare.exit_code == 2 and served == []
    assert "error: slave: no master-to-slave registration" in bare.output, bare.output
    cfg = tmp_path / "slave.yaml"
    rotation = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # 90° about z
    cfg.write_text(f"rotation_slave_from_master: {rotation}\n")
    given = CliRunner().invoke(app, ["slave", "--config", str(cfg)])
    assert given.exit_code == 0, given.output
    assert list(served[0].rotation_slave_from_master) == rotation  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("args", "env", "expected"),
    [
        (["status", "--connect", ""], {}, "--connect '': no endpoint"),
        (["slave", "--connect", "tcp/127.0.0.1:1"], {"PVF_RESTARTS": "abc"},
         "PVF_RESTARTS='abc': valid: a count of restarts"),
        (["vf", "--connect", "tcp/127.0.0.1:1"], {"PVF_RESTARTS": "-1"},
         "PVF_RESTARTS='-1': valid"),
        (["vf", "--connect", "tcp/127.0.0.1:1"], {"PVF_RESTARTS": "²"},
         "PVF_RESTARTS='²': valid"),
        (["vf", "--connect", "tcp/127.0.0.1:1"], {"PVF_RESTARTS": "9" * 5000},
         "PVF_RESTARTS='999"),
    ],
)  # fmt: skip
def test_an_empty_endpoint_or_a_bad_restart_count_is_an_error_not_a_default(
    args: list[str], env: dict[str, str], expected: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Fuzz finding: `--connect ''` fell back to the default endpoint unsaid, and
    # PVF_RESTARTS=abc (or -1) was taken for a restart. Nothing is dialled here.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    for name, value in env.items():
        monkeypatch.setenv(name, value)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert expected in res.output and "Traceback" not in res.output


@pytest.mark.parametrize(
    "what", ["config", "arm_model", "scenario", "deep", "deep_arm_model", "deep_scenario"]
)
def test_a_file_that_is_not_utf8_or_nests_too_deeply_is_one_line_naming_it(
    tmp_path: Path, what: str
) -> None:
    # Fuzz finding: a config, arm model or scenario file that is not UTF-8 (or a YAML
    # nested 100k deep) printed the decoder's message alone, naming no file.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    bad = tmp_path / "bad.yaml"
    if what.startswith("deep"):
        bad.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    else:
        bad.write_bytes(b"mass_kg: \xff\xfe\n")
    if what.endswith("arm_model"):
        cfg = tmp_path / "master.yaml"
        cfg.write_text(f"arm_model: {bad}\n")
        args = ["master", "--config", str(cfg)]
    elif what.endswith("scenario"):
        args = ["sim", "--scenario", str(bad), "--duration", "0.01"]
    else:
        args = ["master", "--config", str(bad)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert str(bad) in res.output and "Traceback" not in res.output, res.output


def test_a_summary_nested_too_deeply_is_one_line_naming_it(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pvf.cli.main import app

    # Fuzz finding: Python's recursion error, naming no file.
    bad = tmp_path / "geometry-adaptation" / "summary.json"
    bad.parent.mkdir()
    bad.write_text("[" * 100_000 + "]" * 100_000)
    res = CliRunner().invoke(app, ["experiment", "compare", "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert f"{bad}: not a readable summary (nested too deeply)" in res.output
    assert "Traceback" not in res.output


def test_sim_require_names_are_stripped_and_checked():
    from pvf.cli.sim import required_services
    from pvf.keys import InvalidKeyError

    assert required_services("master, slave,,vf_engine ") == ("master", "slave", "vf_engine")
    assert required_services("") == ()
    with pytest.raises(InvalidKeyError, match="--require 'sl ave'"):
        required_services("master, sl ave")


def test_pvf_up_takes_the_namespace_and_router_the_operator_verbs_look_at(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Review finding: `pvf up` ignored $PVF_NAMESPACE and $PVF_ZENOH, which `pvf status`,
    # `pedal` and `mode` of the same shell honour: they looked elsewhere and said that
    # nothing answered. The command line still wins (--port).
    from typer.testing import CliRunner

    from pvf.cli.main import app

    monkeypatch.setenv("PVF_NAMESPACE", "lab1")
    monkeypatch.setenv("PVF_ZENOH", "tcp/127.0.0.1:7450")
    res = CliRunner().invoke(app, ["up", "--check"])
    assert res.exit_code == 0, res.output
    assert "watch: tcp/127.0.0.1:7450, namespace 'lab1'" in res.output
    assert "--listen tcp/127.0.0.1:7450" in res.output
    res = CliRunner().invoke(app, ["up", "--port", "7460", "--check"])
    assert res.exit_code == 0 and "watch: tcp/127.0.0.1:7460, namespace 'lab1'" in res.output
    monkeypatch.setenv("PVF_ZENOH", "tcp/127.0.0.1:7450,tcp/127.0.0.1:7451")
    res = CliRunner().invoke(app, ["up", "--check"])
    assert res.exit_code == 2 and "listens on one endpoint" in res.output


def test_pvf_up_applies_the_environment_only_to_variables_the_file_declares(
    monkeypatch: pytest.MonkeyPatch, tmp_path
) -> None:
    # Review finding: with $PVF_ZENOH or $PVF_NAMESPACE set, `pvf up --compose FILE`
    # failed ("unknown variable(s) ROUTER given on the command line") for a file that
    # declares neither, as the shipped examples do.
    import sys

    import yaml
    from typer.testing import CliRunner

    from pvf.cli.main import app

    compose = tmp_path / "c.yaml"
    compose.write_text(
        yaml.safe_dump(
            {
                "vars": {"PORT": "7447"},
                "zenoh": {"connect": ["tcp/127.0.0.1:${PORT}"]},
                "services": {"a": {"program": [sys.executable, "-c", "pass"]}},
            }
        )
    )
    monkeypatch.setenv("PVF_NAMESPACE", "lab1")
    for endpoints in ("tcp/127.0.0.1:7450,", "tcp/127.0.0.1:7450,tcp/127.0.0.1:7451"):
        monkeypatch.setenv("PVF_ZENOH", endpoints)  # (unused by this file: not judged)
        res = CliRunner().invoke(app, ["up", "--compose", str(compose), "--check"])
        assert res.exit_code == 0, res.output
        assert "watch: tcp/127.0.0.1:7447" in res.output  # its own: it declares no ROUTER
