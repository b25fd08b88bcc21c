"""The simulator over Zenoh: CRTK topics are the ROS 2 types they claim, bad commands are
rejected and counted, and a lockstep run of the whole system is deterministic."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import zenoh

from hal.crtk import types as ros
from hal.crtk.types import TYPESTORE
from hal.mujoco.runner import SimRunner
from hal.mujoco.scenario import load_scenario
from hal.mujoco.zenoh_server import SimServer
from pvf.keys import Keys
from pvf.messages import MasterState, decode
from pvf.system import SystemConfig, loopback_system
from pvf.topics import topic_types
from pvf.zenoh_session import (
    build_config,
    free_loopback_port,
    has_matching_subscribers,
    loopback_client_settings,
    loopback_router_settings,
    open_session,
    wait_until,
)


def _sim_alone(watchdog_s: float = 0.03):
    """A sim with no controllers (it does not wait for commands), plus a client session."""
    port = free_loopback_port()
    keys = Keys()
    runner = SimRunner(load_scenario("default"))
    server = SimServer(
        runner,
        loopback_router_settings(port),
        keys,
        lockstep=True,
        wait_for_commands=False,
        watchdog_s=watchdog_s,
    )
    return server, loopback_client_settings(port), keys


def test_crtk_topics_decode_as_the_ros2_types_they_claim():
    server, settings, keys = _sim_alone()
    types = topic_types(keys)
    got: dict[str, bytes] = {}
    with server, zenoh.open(build_config(settings)) as session:
        sub = session.declare_subscriber(
            "**", lambda s: got.setdefault(str(s.key_expr), s.payload.to_bytes())
        )
        # Pedal events go out once, at tick 0: start only when the sim sees the subscriber.
        assert wait_until(lambda: has_matching_subscribers(server._pub["coag"]), 5.0)
        server.run(20)
        assert wait_until(lambda: keys.trocar.measured_cf in got, 5.0)
        sub.undeclare()
    crtk = {k: v for k, v in got.items() if types.get(k) is not None and types[k].encoding == "cdr"}
    expected = {
        keys.mtm.measured_js,
        keys.mtm.measured_cp,
        keys.psm.measured_js,
        keys.psm.measured_cp,
        keys.trocar.measured_cf,
        keys.footpedals.coag,
        keys.footpedals.clutch,
        keys.footpedals.operator_present,
        keys.psm.operating_state,
        keys.mtm.operating_state,
    }
    assert expected <= set(crtk)
    for key, payload in crtk.items():
        assert payload[:4] == b"\x00\x01\x00\x00"  # CDR, little endian
        msg = TYPESTORE.deserialize_cdr(payload, types[key].type_name)  # rosbags' own decoder
        assert type(msg).__msgtype__ == types[key].type_name
    js = TYPESTORE.deserialize_cdr(crtk[keys.mtm.measured_js], ros.JOINT_STATE)
    assert len(js.name) == 7 and js.position.shape == (7,) and np.all(np.isfinite(js.position))


def test_bad_commands_are_rejected_counted_and_never_applied():
    from hal.crtk.codec import encode_joint_state

    # A long watchdog so that a late command is judged on its content, not its age.
    server, settings, keys = _sim_alone(watchdog_s=1e6)
    with server, zenoh.open(build_config(settings)) as session:
        q_before = server.runner.psm.measured_js().position.copy()
        stop = threading.Event()
        th = threading.Thread(target=server.run, args=(100_000, stop), daemon=True)
        th.start()
        try:
            session.put(keys.psm.servo_jp, b"\x00\x01\x00\x00garbage")
            assert wait_until(lambda: server.stats.rejected_commands >= 1, 10.0)
            # Stamped as an answer to a measurement already sent (5 ms back: the sim's
            # clock read from this thread may be mid-tick): one stamped after the sim's
            # tick would be rejected for that alone.
            first_ns = max(0, round(server.runner.time_s * 1e9) - 5_000_000)
            session.put(keys.psm.servo_jp, encode_joint_state(first_ns, [], [0.1, 0.2]))  # size
            assert wait_until(lambda: server.stats.rejected_commands >= 2, 10.0)
            last_error = server.stats.last_error
            q_held = server.runner.psm.measured_js().position.copy()  # never applied: held
            # Past a joint limit by less than the rejection margin: applied, clamped, counted.
            psm = server.runner.world.psm
            over = q_before.copy()
            over[0] = psm.qmax[0] + 0.01 * (psm.qmax[0] - psm.qmin[0])
            # Newer than the last (1 µs), and still not after the sim's clock.
            session.put(keys.psm.servo_jp, encode_joint_state(first_ns + 1000, [], over))
            assert wait_until(lambda: server.stats.clamped_commands >= 1, 10.0), server.stats
        finally:
            stop.set()
            th.join(10.0)
    assert "PSM servo_jp" in last_error and "shape" in last_error
    assert np.allclose(q_held, q_before, atol=1e-3)
    assert server.stats.rejected_commands == 2


def _lockstep_run(transport: str, scheduler: str) -> tuple[np.ndarray, np.ndarray]:
    """1500 lockstep ticks of the default scenario: the master states (t, x, f̂_h, work)
    and, every 10 ticks, the PSM joints and tool tip (the slave's side of the loop)."""
    states: list[MasterState] = []
    psm: list[np.ndarray] = []
    cfg = SystemConfig(transport=transport, scheduler=scheduler)

    def on_tick(r: SimRunner) -> None:
        if r.world.tick % 10 == 0:
            tip = r.psm.measured_cp().position_m
            psm.append(np.concatenate([[r.time_s], r.psm.measured_js().position, tip]))

    with loopback_system(load_scenario("default"), cfg) as (server, settings, keys):
        with zenoh.open(build_config(settings)) as session:
            session.declare_subscriber(
                keys.pvf.master_state,
                lambda s: states.append(decode(MasterState, s.payload.to_bytes())),
            )
            # A query after the declaration on the same link: once answered, the router
            # has the subscriber, so the state of tick 0 is not missed.
            list(session.liveliness().get(keys.alive_all, timeout=2.0))
            server.run(1500, require=cfg.services, on_tick=on_tick)
            assert wait_until(lambda: len(states) >= 300, 5.0)
    master = [(m.t_s, *m.x_m, *m.f_h_hat_n, m.work_j) for m in sorted(states, key=lambda m: m.t_s)]
    return np.array(master), np.array(psm)


def test_lockstep_run_of_the_whole_system_is_deterministic():
    # The same run four times: on one thread (cooperative), in a thread per service twice,
    # then with a session per service over TCP, whose timing differs entirely; the
    # lockstep must not let timing leak in.
    runs = [
        _lockstep_run(tr, sched)
        for tr, sched in (
            ("shared_session", "cooperative"),
            ("shared_session", "threads"),
            ("shared_session", "threads"),
            ("sessions", "threads"),
        )
    ]
    (a, pa) = runs[0]
    assert a.shape == (300, 8) and pa.shape == (150, 10)
    assert np.ptp(pa[:, 7:], axis=0).max() > 1e-3  # the PSM really moved
    for b, pb in runs[1:]:
        assert b.shape == a.shape and pb.shape == pa.shape
        assert np.array_equal(a[:, 0], b[:, 0])  # the same ticks
        # Runs may differ in the last bits (BLAS and SIMD reductions depend on memory
        # alignment, which differs between runs); the stable closed loop keeps that at the
        # round-off level: anything beyond 1e-9 (m, N, J, rad) is a real nondeterminism.
        assert np.max(np.abs(a - b)) < 1e-9
        assert np.max(np.abs(pa - pb)) < 1e-9


def test_record_writes_mcap_with_ros2_and_json_schemas(tmp_path):
    from mcap.reader import make_reader

    from pvf.recorder import McapRecorder

    server, settings, keys = _sim_alone()
    path = tmp_path / "rec.mcap"
    with server, zenoh.open(build_config(settings)) as session:
        with McapRecorder(session, keys, path, {"note": "test"}) as rec:
            server.run(200)
            assert wait_until(lambda: rec.count >= 200, 10.0)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        encodings = {
            summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].encoding
            for c in summary.channels
        }
        messages = list(reader.iter_messages())
    assert encodings["/" + keys.mtm.measured_js] == "ros2msg"
    assert encodings["/" + keys.pvf.sim_tick] == "jsonschema"
    js = [m for _, ch, m in messages if ch.topic == "/" + keys.mtm.measured_js]
    assert len(js) >= 100
    assert TYPESTORE.deserialize_cdr(js[0].data, ros.JOINT_STATE).position.shape == (7,)


def test_a_future_stamped_command_is_rejected_and_does_not_mask_the_watchdog():
    from hal.crtk.codec import encode_joint_state

    server, settings, keys = _sim_alone()
    with server, zenoh.open(build_config(settings)) as session:
        stop = threading.Event()
        th = threading.Thread(target=server.run, args=(100_000, stop), daemon=True)
        th.start()
        try:
            session.put(keys.mtm.servo_jf, encode_joint_state(10**15, [], [], [], np.zeros(7)))
            assert wait_until(lambda: "in the future" in server.stats.last_error, 10.0)
            holds = server.stats.watchdog_holds
            assert wait_until(lambda: server.stats.watchdog_holds > holds + 10, 10.0)
        finally:
            stop.set()
            th.join(10.0)
    assert server.stats.rejected_commands >= 1


def test_a_direct_recorder_on_a_shared_session_writes_every_sample(tmp_path):
    from mcap.reader import make_reader

    from hal.crtk.codec import encode_joint_state
    from pvf.recorder import McapRecorder

    keys = Keys(namespace="test603")
    path = tmp_path / "direct.mcap"
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        with McapRecorder(session, keys, path, direct=True, flush_s=0.01) as rec:
            for k in range(3000):  # more than one drain's worth, from this very thread
                session.put(keys.mtm.measured_js, encode_joint_state(k, [], [float(k)]))
        assert rec.overflows == 0
    with path.open("rb") as f:
        stamps = [
            TYPESTORE.deserialize_cdr(m.data, ros.JOINT_STATE).header.stamp.nanosec
            for _, _, m in make_reader(f).iter_messages()
        ]
    assert stamps == list(range(3000))  # all of them, in order


def test_a_direct_recorder_whose_writer_dies_fails_at_close_and_says_so(tmp_path):
    from hal.crtk.codec import encode_joint_state
    from pvf.mcap_log_process import McapLogError, McapLogProcess
    from pvf.recorder import McapRecorder

    keys = Keys(namespace="test604")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        rec = McapRecorder(session, keys, tmp_path / "direct.mcap", direct=True, flush_s=0.01)
        rec.connect()
        log = rec._log
        assert isinstance(log, McapLogProcess)
        log._proc.kill()
        log._proc.wait()
        for k in range(20_000):  # enough batches to find the pipe broken
            session.put(keys.mtm.measured_js, encode_joint_state(k, [], [float(k)]))
        assert wait_until(lambda: rec.error != "", 10.0)
        with pytest.raises(McapLogError, match="has gone"):
            rec.close()
    rec.close()  # idempotent, and quiet once closed


def test_a_direct_recorder_whose_writer_stops_reading_still_closes_and_says_so(tmp_path):
    import os
    import signal

    from hal.crtk.codec import encode_joint_state
    from pvf.mcap_log_process import McapLogError, McapLogProcess
    from pvf.recorder import McapRecorder

    keys = Keys(namespace="test605")
    with open_session(loopback_router_settings(free_loopback_port())) as session:
        rec = McapRecorder(
            session, keys, tmp_path / "direct.mcap", direct=True, flush_s=0.01, join_timeout_s=1.0
        )
        rec.connect()
        log = rec._log
        assert isinstance(log, McapLogProcess)
        os.kill(log._proc.pid, signal.SIGSTOP)  # alive, reading nothing: the pipe fills
        for k in range(20_000):  # ~1.6 MB, far more than a pipe holds
            session.put(keys.mtm.measured_js, encode_joint_state(k, [], [float(k)]))
        with pytest.raises(McapLogError):
            rec.close()
    assert log._proc.poll() is not None  # the stopped writer was killed, not left behind


def test_a_real_time_sim_stops_when_asked_while_waiting_and_while_ticking():
    # Review finding: `pvf sim --realtime` ran all its ticks after Ctrl-C, and the wait for
    # --require ignored it until its timeout.
    port = free_loopback_port()
    runner = SimRunner(load_scenario("default"))
    server = SimServer(runner, loopback_router_settings(port), Keys(), lockstep=False)
    with server:
        stop = threading.Event()
        stop.set()
        stats = server.run(60_000, stop, require=("master",), require_timeout_s=60.0)
        assert stats.ticks == 0  # returned at once, without the 60 s timeout's error
        stop.clear()
        seen: list[int] = []

        def on_tick(r: SimRunner) -> None:
            seen.append(r.world.tick)
            if len(seen) == 50:
                stop.set()

        stats = server.run(60_000, stop, on_tick=on_tick)  # 60 s of real time, unless stopped
    assert stats.ticks == 50 and len(seen) == 50


def test_pvf_pedal_says_so_when_nothing_takes_the_pedal():
    # Review findings: with only the simulator up, `pvf pedal coag press` printed success
    # and exited 0, the event sent to nobody; and any subscriber (a recorder) counted as
    # the pedal's consumer.
    from typer.testing import CliRunner

    from pvf.cli.main import app

    server, settings, keys = _sim_alone()
    with server:
        stray = server.node.session.declare_subscriber(keys.footpedals.coag, lambda _: None)
        try:
            endpoint = settings.connect[0]
            coag = CliRunner().invoke(app, ["pedal", "coag", "press", "--connect", endpoint])
            clutch = CliRunner().invoke(app, ["pedal", "clutch", "tap", "--connect", endpoint])
        finally:
            stray.undeclare()
    assert coag.exit_code != 0 and "no vf_engine service runs" in coag.output, coag.output
    assert clutch.exit_code != 0 and "no slave service runs" in clutch.output, clutch.output
    assert "pedal coag: press" not in coag.output


def test_pvf_mode_and_tare_name_the_missing_service_at_once():
    # Review finding: with the engine (or the trocar service) down, `mode` and `tare`
    # waited out their timeout and then said the service "did not report".
    from typer.testing import CliRunner

    from pvf.cli.main import app

    server, settings, _ = _sim_alone()
    endpoint = settings.connect[0]
    with server:
        mode = CliRunner().invoke(app, ["mode", "pose", "--connect", endpoint, "--timeout", "30"])
        tare = CliRunner().invoke(app, ["tare", "--connect", endpoint, "--timeout", "30"])
    assert mode.exit_code == 2 and "no vf_engine service runs at" in mode.output, mode.output
    assert "alive: sim" in mode.output
    assert tare.exit_code == 2 and "no trocar_sensor service runs at" in tare.output
