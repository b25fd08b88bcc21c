"""deploy/compose: the typed compose file, the supervisor, and the whole system through it.

The system tests run ``python -m deploy.compose`` as a separate process on a free
loopback port (multicast scouting is off in every session), lockstep, default scenario.
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from deploy.compose import ComposeError, load_compose, parse_assignments, run_compose
from deploy.config import parse_compose
from pvf.zenoh_session import free_loopback_port, wait_until

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("sim", "master", "slave", "trocar", "vf")
TOKENS = {"sim": "sim", "master": "master", "slave": "slave", "trocar": "trocar_sensor",
          "vf": "vf_engine"}  # fmt: skip


def tree(**services: dict) -> dict:
    """A small compose tree of programs (this interpreter), watching a dead port."""
    return {
        "vars": {"PY": sys.executable, "PORT": str(free_loopback_port())},
        "zenoh": {"connect": ["tcp/127.0.0.1:${PORT}"]},
        "services": services,
    }


def prog(code: str, **extra: object) -> dict:
    return {"program": ["${PY}", "-c", code], **extra}


# ---------------------------------------------------------------- the compose file


def test_shipped_file_starts_the_router_first_and_names_every_token() -> None:
    cfg = load_compose(values={"PORT": "7450", "DURATION": "1.5"})
    assert cfg.start_order()[0] == "sim"
    assert cfg.stop_levels()[-1] == ["sim"]  # the router goes last
    assert {n: s.ready.liveliness for n, s in cfg.services.items() if s.ready} == TOKENS
    assert cfg.services["sim"].command[-2:] == ("--duration", "1.5")
    assert all("tcp/127.0.0.1:7450" in s.command for s in cfg.services.values() if s.command)
    assert cfg.services["sim"].restart.policy == "no"
    assert cfg.services["master"].restart.policy == "on-failure"


def test_an_empty_variable_drops_the_optional_argument() -> None:
    cfg = load_compose(values={"DURATION": ""})
    assert "--duration" not in cfg.services["sim"].command


def test_rt_priority_variables_reach_every_command_and_are_off_by_default() -> None:
    def priorities(cfg) -> dict[str, str]:  # type: ignore[no-untyped-def]
        out = {}
        for name, svc in cfg.services.items():
            cmd = list(svc.command)
            if "--rt-priority" in cmd:
                out[name] = cmd[cmd.index("--rt-priority") + 1]
        return out

    assert priorities(load_compose()) == {}
    cfg = load_compose(values={"RT_PRIORITY": "80", "SIM_RT_PRIORITY": "81"})
    assert priorities(cfg) == {"sim": "81", "master": "80", "slave": "80", "trocar": "80",
                               "vf": "80"}  # fmt: skip


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda t: t["services"]["a"].update(restart={"policy": "sometimes"}),
         "services.a.restart.policy"),
        (lambda t: t["services"]["a"].update(restart="maybe"), "services.a.restart.policy"),
        (lambda t: t["services"]["a"].update(ready={"liveliness": "a", "timeout_s": -1}),
         "services.a.ready.timeout_s"),
        (lambda t: t["services"]["a"].update(ready={"liveliness": "a/b"}),
         "services.a.ready.liveliness"),
        (lambda t: t["services"]["a"].update(ready={}), "services.a.ready"),
        (lambda t: t["services"]["a"].update(depends_on=["nobody"]), "services.a.depends_on"),
        (lambda t: t["services"]["a"].update(colour="red"), "services.a.colour"),
        (lambda t: t["services"]["a"].update(command=["simulate"]), "services.a.command"),
        (lambda t: t["services"]["a"].update(command=["up"]), "services.a.command"),
        (lambda t: t["services"]["a"].update(stop_grace_s=0), "services.a.stop_grace_s"),
        (lambda t: t.update(zenoh={"connect": ["tcp/127.0.0.1:notaport"]}), "zenoh.connect"),
        (lambda t: t.update(zenoh={"connect": []}), "zenoh.connect"),
        # Valid syntax, but no address to connect to (it was a traceback, after the banner):
        (lambda t: t.update(zenoh={"connect": ["tcp/0.0.0.0:7447"]}), "zenoh.connect"),
        (lambda t: t.update(namespace="a/*"), "namespace"),
        # Review finding: a readiness probe of another host was accepted.
        (lambda t: t["services"]["a"].update(ready={"tcp": "tcp/192.0.2.10:7448"}),
         "services.a.ready.tcp"),
        (lambda t: t["services"]["a"]["program"].append("${NOPE}"), "services.a.program.3"),
        (lambda t: t["services"]["a"]["program"].append("${PORT"), "services.a.program.3"),
    ],
)  # fmt: skip
def test_errors_name_the_field(change, field: str) -> None:
    t = tree(a=prog("pass"))
    change(t)
    with pytest.raises(ComposeError) as err:
        parse_compose(t, {}, source="x.yaml")
    assert f"x.yaml: {field}" in str(err.value), str(err.value)


def test_a_compose_file_that_is_not_utf8_is_one_error_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"\xff\xfe\x00services: {}")
    with pytest.raises(ComposeError, match=r"cannot read compose file .*bad\.yaml: 'utf-8'"):
        load_compose(bad)


def test_a_cycle_and_an_unknown_variable_are_named() -> None:
    t = tree(a=prog("pass", depends_on=["b"]), b=prog("pass", depends_on=["a"]))
    with pytest.raises(ComposeError, match=r"services: .*cycle: a -> b -> a"):
        parse_compose(t, {})
    with pytest.raises(ComposeError, match=r"unknown variable\(s\) PROT .*declared in vars: PY"):
        parse_compose(tree(a=prog("pass")), {"PROT": "1"})
    with pytest.raises(ComposeError, match="expected NAME=VALUE"):
        parse_assignments(["PORT"])


def test_yaml_bare_no_is_the_no_policy(tmp_path: Path) -> None:
    # YAML 1.1 reads `no` as false; both spellings must mean the "no" policy.
    path = tmp_path / "c.yaml"
    path.write_text(
        "vars: {PY: python}\n"
        "zenoh: {connect: [tcp/127.0.0.1:7447]}\n"
        "services:\n"
        "  a: {program: [python, -c, pass], restart: no}\n"
        "  b: {program: [python, -c, pass], restart: {policy: no, max_restarts: 0}}\n"
    )
    cfg = load_compose(path)
    assert [s.restart.policy for s in cfg.services.values()] == ["no", "no"]


def test_the_readme_example_is_a_valid_compose_file() -> None:
    readme = (ROOT / "deploy" / "README.md").read_text()
    block = readme.split("### The compose file", 1)[1].split("```yaml\n", 1)[1].split("```")[0]
    cfg = parse_compose(yaml.safe_load(block), {"DURATION": "2"})
    assert cfg.start_order()[0] == "sim"
    assert cfg.services["sim"].command[-2:] == ("--duration", "2")


def test_check_parses_every_command_as_its_service_would_and_finds_every_program(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # Review finding: --set MODE=turbo, --scenario nosuch, --duration inf and a program
    # not installed all passed --check (exit 0) and failed only once started.
    from deploy.preflight import problems

    assert problems(load_compose()) == []
    turbo = problems(load_compose(values={"MODE": "turbo"}))
    assert len(turbo) == 5 and all("No such option: --turbo" in p for p in turbo), turbo
    nosuch = problems(load_compose(values={"SCENARIO": "nosuch"}))
    assert {p.split(":")[0] for p in nosuch} == {"sim", "slave"}  # both load the scenario
    assert all("--scenario 'nosuch': no scenario file" in p for p in nosuch), nosuch
    (inf,) = problems(load_compose(values={"DURATION": "inf"}))
    assert inf.startswith("sim: ") and "'--duration'" in inf
    t = tree(a={"command": ["master", "--help"]})  # review finding: a traceback
    (helped,) = problems(parse_compose(t, {}))
    assert helped.startswith("a: pvf master --help: it would print and exit"), helped
    assert "Usage" not in capsys.readouterr().out  # the check says so; it prints no help
    t = tree(a={"program": ["no-such-program-here"]})
    assert problems(parse_compose(t, {})) == [
        "a: no-such-program-here: not found (not a file, not on the PATH)"
    ]


# ---------------------------------------------------------------- the supervisor


def test_on_failure_restarts_with_backoff_then_fails_the_run() -> None:
    restart = {"policy": "on-failure", "max_restarts": 2, "backoff_s": 0.01}
    # Each run prints how many times it was restarted (a restarted VF engine starts its
    # tank at ε from it).
    body = "import os, sys; print('restarts', os.environ['PVF_RESTARTS'], flush=True); sys.exit(3)"
    cfg = parse_compose(tree(a=prog(body, restart=restart)), {})
    out = io.StringIO()
    assert run_compose(cfg, out=out, colour=False) == 1
    text = out.getvalue()
    assert "restart 1/2 in 0.01 s" in text and "restart 2/2 in 0.02 s" in text, text
    assert all(f"restarts {n}" in text for n in (0, 1, 2)), text
    assert "required service a failed (exit code 3, after 2 restart(s))" in text, text


def test_a_required_service_that_exits_unasked_is_restarted_or_fails_the_run() -> None:
    # Review finding: the pvf verbs exit 0 on SIGTERM, and a stray `kill` of the master
    # ("exited (exit code 0)") left the run going on without one. A service exits as a
    # success only if it is meant to (one_shot).
    restart = {"policy": "on-failure", "max_restarts": 1, "backoff_s": 0.01}
    body = "import sys; print('up', flush=True); sys.exit(0)"
    out = io.StringIO()
    assert run_compose(parse_compose(tree(a=prog(body, restart=restart)), {}), out=out) == 1
    text = out.getvalue()
    assert "restart 1/1 in 0.01 s" in text, text
    assert "required service a stopped unasked (exit code 0, after 1 restart(s))" in text, text
    done = prog(body, restart=restart, one_shot=True)
    out = io.StringIO()
    assert run_compose(parse_compose(tree(a=done), {}), out=out) == 0, out.getvalue()
    assert "restart" not in out.getvalue()


class _SlowOut(io.StringIO):
    """A terminal slower than the child writes (0.2 ms a line)."""

    def write(self, text: str) -> int:
        time.sleep(2e-4)  # (the slowness under test, not a synchronisation)
        return super().write(text)


def test_a_childs_last_lines_reach_a_slow_terminal_before_the_verdict() -> None:
    # Review finding: the drain gave each pipe 2 s, and a slow reader lost the last
    # thousand of 30 000 lines (a traceback, a summary), printed after the verdict.
    body = "import sys\nfor i in range(15000): print(i)\nprint('LAST', flush=True)"
    out = _SlowOut()
    assert run_compose(parse_compose(tree(a=prog(body, one_shot=True)), {}), out=out) == 0
    text = out.getvalue()
    last = re.search(r"^a +\| LAST$", text, re.MULTILINE)
    assert last is not None and len(re.findall(r"^a +\| ", text, re.MULTILINE)) == 15001
    assert last.start() < text.index("a exited"), text[-500:]


@pytest.mark.parametrize("path", ["deploy/compose.yaml", "deploy/examples/robot-host.yaml"])
def test_the_shipped_simulators_end_as_a_success(path: str) -> None:
    # Review finding: once an unasked exit counted as a failure, a simulator ending with
    # its duration failed every run not ended by --until sim (`pvf up --until ''`).
    import yaml as _yaml

    raw = _yaml.safe_load((ROOT / path).read_text())
    assert raw["services"]["sim"]["one_shot"] is True


def test_the_backoff_stops_at_its_cap_however_many_restarts() -> None:
    # Review finding: backoff_factor ** (restart − 1) overflowed (a traceback) before the
    # cap applied, every field within its range.
    from deploy.config import RestartPolicy

    policy = RestartPolicy(policy="always", max_restarts=1000, backoff_s=0.5, backoff_factor=10)
    assert policy.delay_s(1) == 0.5 and policy.delay_s(2) == min(5.0, policy.backoff_max_s)
    assert policy.delay_s(1000) == policy.backoff_max_s


def test_readiness_timeout_names_who_is_missing_and_stops_the_rest() -> None:
    t = tree(
        quick=prog("print('hello', flush=True)", restart="no", required=False),
        ghost=prog("import time; time.sleep(60)", ready={"liveliness": "ghost", "timeout_s": 1}),
    )
    out = io.StringIO()
    t0 = time.monotonic()
    assert run_compose(parse_compose(t, {}), out=out, colour=False) == 1
    text = out.getvalue()
    assert time.monotonic() - t0 < 10.0, text
    assert "not live after 1 s: ghost (liveliness pvf/alive/ghost)" in text, text
    assert "cannot reach Zenoh at tcp/127.0.0.1:" in text, text
    assert "quick   | hello" in text, text  # prefixed, padded to the longest name
    assert re.search(r"ghost stopped \((exit code 0|killed by SIGTERM)\)", text), text


def test_it_refuses_to_start_beside_a_system_already_running_there() -> None:
    # Review finding: on a busy port our router failed to bind while the other services
    # came up live on the other system (two masters on one MTM for a moment).
    from pvf.keys import Keys
    from pvf.zenoh_session import declare_alive_token, loopback_router_settings, open_session

    t = tree(
        sim=prog("import time; time.sleep(60)", ready={"liveliness": "sim", "timeout_s": 5}),
    )
    port = int(t["vars"]["PORT"])
    with open_session(loopback_router_settings(port)) as other:
        token = declare_alive_token(other, Keys(), "sim")  # another system's simulator
        out = io.StringIO()
        assert run_compose(parse_compose(t, {}), out=out, colour=False) == 1
        token.undeclare()
    text = out.getvalue()
    assert f"sim already live at tcp/127.0.0.1:{port}: another passive-vf system" in text, text
    assert "started sim" not in text, text  # nothing of ours was started


# ---------------------------------------------------------------- the whole system


class Compose:
    """``python -m deploy.compose`` in a child process, its output collected by a thread."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "deploy.compose", "--no-colour", *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def wait(self, timeout_s: float) -> int:
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        self._reader.join(timeout=5.0)
        return code

    def pids(self) -> dict[str, int]:
        return {m[1]: int(m[2]) for m in re.finditer(r"started (\w+) \(pid (\d+)\)", self.text)}


def gone(pid: int) -> bool:
    """No such process, or only a zombie (dead, its parent not yet reaped it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def members_of(pgids: set[int]) -> list[int]:
    """Live processes whose process group is one of ``pgids`` (the children's own)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and not gone(int(entry.name)):
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) in pgids:  # state, ppid, pgrp
                out.append(int(entry.name))
    return out


def run_args(port: int, duration_s: float) -> list[str]:
    return ["--set", f"PORT={port}", "--set", f"DURATION={duration_s:g}",
            "--set", "MODE=lockstep", "--set", "SCENARIO=default", "--until", "sim"]  # fmt: skip


@pytest.mark.integration
def test_whole_system_runs_a_finite_lockstep_experiment() -> None:
    t0 = time.monotonic()
    c = Compose(*run_args(free_loopback_port(), 1.5))
    code = c.wait(timeout_s=90.0)
    wall_s = time.monotonic() - t0
    print(f"\nsmoke test: whole system, 1.5 s simulated, {wall_s:.1f} s wall")
    assert code == 0, c.text
    for name in SERVICES:
        assert f"compose | {name} is live (liveliness pvf/alive/{TOKENS[name]})" in c.text, c.text
    done = re.search(r"^sim +\| sim: done, (\d+) ticks, (\d+) lockstep timeouts", c.text, re.M)
    assert done is not None, c.text
    assert (int(done[1]), int(done[2])) == (1500, 0), done[0]
    assert all(gone(pid) for pid in c.pids().values()), c.text


@pytest.mark.integration
def test_sigterm_stops_every_child_and_leaves_no_orphans() -> None:
    c = Compose(*run_args(free_loopback_port(), 600.0))  # would run for minutes
    try:
        live = wait_until(lambda: "all 5 services are live" in c.text, 60.0, poll_s=0.02)
        assert live, c.text
        pids = c.pids()
        assert sorted(pids) == sorted(SERVICES), c.text
        c.proc.send_signal(signal.SIGTERM)
        assert c.wait(timeout_s=30.0) == 128 + signal.SIGTERM, c.text
    finally:
        if c.proc.poll() is None:
            c.proc.kill()
    assert wait_until(lambda: all(gone(p) for p in pids.values()), 5.0), c.text
    assert members_of(set(pids.values())) == [], c.text
    for name in ("master", "slave", "trocar", "vf"):  # stopped by SIGTERM, cleanly
        assert f"{name} stopped (exit code 0)" in c.text, c.text
    assert c.text.index("master stopped") < c.text.index("stopping sim"), c.text


def _sleepers(tmp_path: Path) -> Path:
    """Children that would run for 10 min, one with a grandchild in its group, and one
    that exits at once, leaving its own child behind."""
    t = tree(
        sleeper=prog("import time; print('up', flush=True); time.sleep(600)"),
        parent={"program": ["sh", "-c", "sleep 600 & echo grandchild $!; wait"]},
        leaver={"program": ["sh", "-c", "sleep 600 & echo leftover $!"], "one_shot": True},
    )
    path = tmp_path / "sleepers.yaml"
    path.write_text(yaml.safe_dump(t))
    return path


# SIGHUP: a closed terminal or a dropped ssh (review finding: it ended the supervisor at
# once, its children all stopped together by their parent-death signal, in no order).
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_no_orphans_when_the_supervisor_is_stopped_or_killed(tmp_path: Path, sig) -> None:
    c = Compose("-f", str(_sleepers(tmp_path)))
    try:
        ready = ("grandchild", "leftover", "sleeper | up", "leaver exited")
        assert wait_until(lambda: all(r in c.text for r in ready), 30.0), c.text
        pids = c.pids()
        found = re.search(r"grandchild (\d+)", c.text)
        left = re.search(r"leftover (\d+)", c.text)
        assert found is not None and left is not None, c.text
        grandchild = int(found[1])
        # A service that exited leaves nothing running in its process group.
        assert wait_until(lambda: gone(int(left[1])), 10.0), c.text
        pids.pop("leaver")
        c.proc.send_signal(sig)
        code = c.wait(timeout_s=30.0)
    finally:
        if c.proc.poll() is None:
            c.proc.kill()
    if sig != signal.SIGKILL:  # an orderly stop, reported as stopped by that signal
        assert code == 128 + sig and "stopping sleeper" in c.text, c.text
    # SIGTERM, SIGHUP: the supervisor stops each process group. SIGKILL: the kernel sends its
    # children SIGTERM (PR_SET_PDEATHSIG); a grandchild is then out of reach (see README).
    wait_for = [*pids.values(), grandchild] if sig != signal.SIGKILL else list(pids.values())
    assert wait_until(lambda: all(gone(p) for p in wait_for), 10.0), (wait_for, c.text)
    if sig == signal.SIGKILL and not gone(grandchild):
        print(f"\nSIGKILLed supervisor: grandchild {grandchild} survived (expected); killing it")
        os.kill(grandchild, signal.SIGKILL)  # do not leave it behind ourselves


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).resolve().parents[2] / "deploy").glob("**/*.yaml")),
    ids=lambda p: p.name,
)
def test_every_shipped_compose_file_is_valid(path: Path) -> None:
    # The examples were checked by nothing: a service added to one (the robot-side
    # watchdog) must name a pvf verb that exists, and depend on services that do.
    from deploy.config import load_compose

    compose = load_compose(path, {"MODE": "realtime"})
    assert compose.services


def test_the_liveliness_watch_waits_at_most_a_second_for_a_handshake() -> None:
    # Review finding: the watch opens its session on the supervisor's loop with zenoh's
    # 10 s handshake wait, so a port that accepts TCP and says nothing held readiness
    # timeouts and Ctrl-C 10 s per attempt. The wait reaches zenoh's configuration, which
    # takes it (a key it did not know would raise here).
    from deploy.liveliness import OPEN_TIMEOUT_MS, LivelinessWatch
    from pvf.keys import Keys
    from pvf.zenoh_session import build_config

    watch = LivelinessWatch(("tcp/127.0.0.1:7447",), Keys(), lambda name, alive: None)
    entries = watch.settings.config_entries()
    assert entries["transport/unicast/open_timeout"] == OPEN_TIMEOUT_MS <= 1000
    config = build_config(watch.settings)
    assert "1000" in config.get_json("transport/unicast/open_timeout")
