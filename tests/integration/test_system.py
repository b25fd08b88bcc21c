"""Every service in one process over real Zenoh sessions on loopback, lockstep.

These tests keep the wire path: a client session per service over loopback TCP
(``transport="sessions"``); the in-process shared session is what the experiments use, and
tests/integration/test_sim_wire.py checks that both give the same run.

Scenario: the built-in default (seed 1): the surgeon moves the handle down 10.5 cm and
along 10 cm between t = 1 s and 7 s, the tool pressing the phantom (≈ 0.9 N) from ≈ 3.3 s.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from typer.testing import CliRunner

from hal.crtk.codec import encode_joy
from hal.mujoco.scenario import load_scenario
from pvf.cli.main import app
from pvf.messages import FixtureCommandMsg, MasterState, TrocarState, VFState, decode
from pvf.system import SystemConfig, loopback_system
from pvf.zenoh_session import wait_until
from services.vf_engine.io_types import Mode
from services.vf_engine.node import EngineNodeConfig

WIRE = SystemConfig(transport="sessions")


@contextmanager
def running_system(scenario, cfg: SystemConfig) -> Iterator[tuple]:
    """The in-process system on loopback, its simulator serving (up to 60 s simulated) on a
    thread until the block ends."""
    with loopback_system(scenario, cfg) as (server, settings, keys):
        stop = threading.Event()
        th = threading.Thread(target=server.run, args=(60_000, stop, cfg.services), daemon=True)
        th.start()
        try:
            yield server, settings, keys
        finally:
            stop.set()
            th.join(30.0)


class Probe:
    """Collects decoded messages of a few topics (callback appends only)."""

    def __init__(self, session, keys):
        self.vf: list[VFState] = []
        self.cmd: list[FixtureCommandMsg] = []
        self.master: list[MasterState] = []
        self.trocar: list[TrocarState] = []
        self._subs = [
            session.declare_subscriber(
                keys.pvf.vf_state, lambda s: self.vf.append(decode(VFState, s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.pvf.vf_command,
                lambda s: self.cmd.append(decode(FixtureCommandMsg, s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                keys.pvf.master_state,
                lambda s: self.master.append(decode(MasterState, s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                keys.pvf.trocar_state,
                lambda s: self.trocar.append(decode(TrocarState, s.payload.to_bytes())),
            ),
        ]


def test_slave_follows_the_master_at_the_scale():
    # Tolerance 0.5 mm on a 2 cm tool motion: PID tracking and the one-tick setpoint lag.
    scenario = load_scenario("default")
    trace = []
    with loopback_system(scenario, WIRE) as (server, _, _):
        runner = server.runner
        R_sm = runner.world.rotation_psm_base_from_mtm_base()

        def on_tick(r):
            if r.world.tick % 100 == 0:
                tr = r.truth()
                trace.append(
                    (tr.t_s, tr.mtm_tool_pose[:3, 3].copy(), tr.psm_tool_pose[:3, 3].copy())
                )

        stats = server.run(3200, require=WIRE.services, on_tick=on_tick)
    assert stats.lockstep_timeouts == 0 and stats.rejected_commands == 0
    t0 = next(i for i, (t, _, _) in enumerate(trace) if t >= 0.5)
    _, h0, p0 = trace[t0]
    _, h1, p1 = trace[-1]
    expected = 0.2 * R_sm @ (h1 - h0)
    assert np.linalg.norm(h1 - h0) > 0.05  # the hand really moved
    assert np.linalg.norm((p1 - p0) - expected) < 5e-4


def test_geometry_mode_records_fits_and_pulls_the_master():
    scenario = load_scenario("default")
    cfg = WIRE.model_copy(update={"engine": EngineNodeConfig(initial_mode=Mode.GEOMETRY)})
    with loopback_system(scenario, cfg) as (server, settings, keys):
        import zenoh

        from pvf.zenoh_session import build_config

        with zenoh.open(build_config(settings)) as session:
            probe = Probe(session, keys)

            def on_tick(r):
                tick = r.world.tick
                if tick in (3600, 7000):  # hold coag over the stroke in contact
                    session.put(
                        keys.footpedals.coag,
                        encode_joy(tick * 1_000_000, [1 if tick == 3600 else 0]),
                    )

            stats = server.run(9500, require=cfg.services, on_tick=on_tick)
            assert wait_until(lambda: len(probe.vf) > 1800, 5.0)
    assert stats.lockstep_timeouts == 0
    recording = [s for s in probe.vf if s.phase == "recording"]
    assert recording and max(s.n_points for s in recording) >= 8
    after = [s for s in probe.vf if s.t_s > 7.2]
    assert max(s.fixture_version for s in after) == 1
    assert max(s.k_n_per_m for s in after) > 100.0
    # Pulls toward the fixture: the rendered spring force points from the handle to x_d.
    cmds = {round(c.t_s * 1000): c for c in probe.cmd}
    dots = []
    for ms in probe.master:
        c = cmds.get(round(ms.t_s * 1000) - 5)
        if c is None or c.stiffness_n_per_m < 50.0:
            continue
        P = np.array(c.projector).reshape(3, 3)
        e = P @ (np.array(c.x_d_m) - np.array(ms.x_m))
        if np.linalg.norm(e) > 1e-4:
            dots.append(np.dot(ms.f_vf_n, e) / np.linalg.norm(e))
    assert len(dots) > 20 and np.median(dots) > 0.0


@pytest.mark.parametrize("transport", ["sessions", "shared_session"])
def test_cli_mode_and_pedal_change_the_running_system(transport):
    # Also in process: the CLI's commands reach services that share the router's session.
    scenario = load_scenario("default")
    cfg = SystemConfig(transport=transport)
    cli = CliRunner()
    with running_system(scenario, cfg) as (_server, settings, keys):
        import zenoh

        from pvf.zenoh_session import build_config

        endpoint = settings.connect[0]
        with zenoh.open(build_config(settings)) as session:
            probe = Probe(session, keys)
            assert wait_until(lambda: len(probe.vf) > 10, 30.0)
            # The start-up tare is over; a payload that is not a TareCommand is
            # rejected and counted, and starts no tare; `pvf tare` starts one.
            assert wait_until(lambda: probe.trocar and not probe.trocar[-1].taring, 30.0)
            n, rejected = len(probe.trocar), probe.trocar[-1].rejected
            session.put(keys.pvf.trocar_tare, b"tare!")
            assert wait_until(lambda: probe.trocar[-1].rejected > rejected, 20.0)
            assert not any(s.taring for s in probe.trocar[n:])
            n = len(probe.trocar)
            res = cli.invoke(app, ["tare", "--connect", endpoint, "--timeout", "20"])
            assert res.exit_code == 0, res.output
            assert "trocar: tared" in res.output
            assert any(s.taring for s in probe.trocar[n:])
            # The start-up tare and this one:
            assert wait_until(lambda: probe.trocar[-1].tares_taken == 2, 20.0)
            # Bad input to the engine and the slave is counted in their states, with why.
            session.put(keys.pvf.mode, b"pose!")
            session.put(keys.footpedals.clutch, b"\x00\x01\x00\x00junk")
            assert wait_until(lambda: probe.vf[-1].inputs_rejected == 1, 20.0)
            assert probe.vf[-1].inputs_last_error.startswith(f"{keys.pvf.mode}: ModeCommand")
            res = cli.invoke(app, ["mode", "geometry", "--connect", endpoint, "--timeout", "20"])
            assert res.exit_code == 0, res.output
            assert "mode: geometry" in res.output
            res = cli.invoke(app, ["pedal", "coag", "press", "--connect", endpoint])
            assert res.exit_code == 0, res.output
            assert wait_until(lambda: probe.vf[-1].phase == "recording", 20.0)
            res = cli.invoke(app, ["status", "--connect", endpoint, "--window", "0.5"])
            assert (
                res.exit_code == 0 and "vf_engine" in res.output and "mode geometry" in res.output
            )
            # The master's torque stream is timed after the joint state it answers.
            jf = next(ln for ln in res.output.splitlines() if keys.mtm.servo_jf in ln)
            assert jf.rstrip().endswith("ms"), res.output
            trocar = next(ln for ln in res.output.splitlines() if "trocar: contact" in ln)
            # The one bad tare payload above is the only rejection; no frame mismatch:
            assert f"rejected 1, last: {keys.pvf.trocar_tare}: TareCommand" in trocar, res.output
            assert "wrong frame" not in trocar
            inputs = next(ln for ln in res.output.splitlines() if "inputs rejected" in ln)
            assert "master 0, slave 1, vf 1; last: slave: " in inputs, res.output
            assert f"vf: {keys.pvf.mode}: ModeCommand" in inputs, res.output


def test_cli_says_clearly_when_nothing_answers():
    from pvf.zenoh_session import free_loopback_port

    res = CliRunner().invoke(
        app, ["mode", "pose", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}"]
    )
    assert res.exit_code == 2
    assert "is the system up?" in res.output


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-q"])


def test_the_slave_does_not_follow_without_the_operator():
    # Same hand motion as above, but the operator's head is not in the console: the PSM
    # must hold (SPEC §7: teleoperation only while the operator is present).
    base = load_scenario("default")
    scenario = base.model_copy(
        update={"surgeon": base.surgeon.model_copy(update={"operator_present_at_start": False})}
    )
    trace = []
    with loopback_system(scenario, WIRE) as (server, _, _):

        def on_tick(r):
            if r.world.tick % 100 == 0:
                tr = r.truth()
                trace.append((tr.mtm_tool_pose[:3, 3].copy(), tr.psm_tool_pose[:3, 3].copy()))

        stats = server.run(3200, require=WIRE.services, on_tick=on_tick)
    assert stats.lockstep_timeouts == 0
    (h0, p0), (h1, p1) = trace[5], trace[-1]
    assert np.linalg.norm(h1 - h0) > 0.05  # the hand moved the MTM
    assert np.linalg.norm(p1 - p0) < 1e-3  # the PSM held (PID settling only)


def test_pvf_record_writes_a_readable_log_refuses_to_overwrite_and_survives_sigterm(tmp_path):
    # Review finding: a SIGTERM or SIGHUP left an MCAP file no reader could open (only
    # Ctrl-C was handled), and an existing recording was overwritten without a word.
    import os
    import selectors
    import signal
    import subprocess
    import sys

    from mcap.reader import make_reader

    def messages(path) -> int:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()  # needs the footer: a closed file
        assert summary is not None and summary.statistics is not None
        return summary.statistics.message_count

    scenario = load_scenario("default")
    cfg = SystemConfig(transport="shared_session")
    with running_system(scenario, cfg) as (server, settings, _keys):
        endpoint = settings.connect[0]
        log = tmp_path / "session.mcap"
        cli = CliRunner()
        handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        res = cli.invoke(app, ["record", str(log), "--duration", "0.5", "--connect", endpoint])
        assert res.exit_code == 0, res.output
        assert messages(log) > 0
        # Its signal handlers went with it (review finding: left installed, they made
        # the test process deaf to Ctrl-C and SIGTERM).
        assert {sig: signal.getsignal(sig) for sig in handlers} == handlers
        res = cli.invoke(app, ["record", str(log), "--duration", "0.5", "--connect", endpoint])
        assert res.exit_code != 0 and "exists; give --force" in res.output
        res = cli.invoke(
            app, ["record", str(log), "--duration", "0.2", "--force", "--connect", endpoint]
        )
        assert res.exit_code == 0, res.output
        # A separate process, stopped by SIGTERM once it records: the file is closed.
        term = tmp_path / "term.mcap"
        cmd = [sys.executable, "-m", "pvf.cli.main", "record", str(term), "--connect", endpoint]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            sel = selectors.DefaultSelector()
            sel.register(proc.stdout, selectors.EVENT_READ)
            assert sel.select(timeout=60.0), "pvf record printed nothing"
            assert b"recording to" in proc.stdout.readline()
            # Its subscription has reached us (a probe key nobody else takes), and the
            # sim has served 200 ticks since: there is something to record.
            import zenoh

            from pvf.zenoh_session import build_config, has_matching_subscribers

            with zenoh.open(build_config(settings)) as probe_session:
                pub = probe_session.declare_publisher("pvf/test/record_probe")
                assert wait_until(lambda: has_matching_subscribers(pub), 30.0)
                ticks = server.stats.ticks
                assert wait_until(lambda: server.stats.ticks > ticks + 200, 30.0)
            os.kill(proc.pid, signal.SIGTERM)
            out, _ = proc.communicate(timeout=60.0)
        finally:
            proc.kill()
        assert proc.returncode == 0, out
        assert b"recorded" in out and messages(term) > 0
