"""Child processes of ``bench/loop_latency.py``, and how the parent starts and stops them.

Holds the bench's shared constants, spawning a child in its own process group (optionally
under SCHED_FIFO), waiting for a line of its log, killing every child on exit, and the
three children the parent re-invokes the entry script for (``--child ping|echo|sim``): the
Zenoh ping and echo of the round-trip phase, and the probed real-time simulator.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pvf.realtime import set_realtime_priority

PAYLOAD_B = 200
WARMUP_TICKS = 500
# --fifo: SCHED_FIFO priorities, above every normal process (the kernel's RT throttling
# stays on); the simulator, standing in for the dVRK's hardware loop, above the services.
FIFO_SERVICES, FIFO_SIM = 10, 11
# --fifo ranked: the teleoperation loops (slave, master) first, then the light 200 Hz VF
# engine, the trocar last. Strictly rate-monotonic (the engine last) starved the engine
# completely on 2 cores; here the trocar starves instead: the demand exceeds the cores.
FIFO_RANKED = {"sim": 15, "slave": 14, "master": 14, "vf": 13, "trocar": 12}


def fifo_priority(fifo: str, service: str) -> int:
    """The SCHED_FIFO priority of ``service`` under ``--fifo`` (0: the normal scheduler)."""
    if fifo == "ranked":
        return FIFO_RANKED[service]
    if service == "sim":
        return FIFO_SIM if fifo else 0
    return FIFO_SERVICES if fifo == "all" else 0


SERVICES = ("master", "slave", "trocar", "vf")
_children: list[subprocess.Popen[bytes]] = []


# ---------------------------------------------------------------- spawning and stopping


def kill_children() -> None:
    """SIGTERM every child's process group, then SIGKILL those still there after 3 s."""
    for p in _children:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
    deadline = time.monotonic() + 3.0
    for p in _children:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    _children.clear()


def spawn(args: list[str], log: Path, fifo: int = 0) -> subprocess.Popen[bytes]:
    """Start a child in its own process group (``fifo`` > 0: that SCHED_FIFO priority, for
    all its threads)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")

    def realtime() -> None:  # as ``pvf ... --rt-priority`` does, for any child
        set_realtime_priority(fifo)

    with log.open("wb") as out:
        p = subprocess.Popen(
            args,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            preexec_fn=realtime if fifo else None,
        )
    _children.append(p)
    return p


def pvf_cmd(*args: str) -> list[str]:
    """The ``pvf`` command line for ``args`` (this venv's entry point, else ``-m``)."""
    exe = Path(sys.executable).with_name("pvf")
    return [str(exe), *args] if exe.exists() else [sys.executable, "-m", "pvf.cli.main", *args]


def wait_log(log: Path, pattern: str, proc: subprocess.Popen[bytes], timeout_s: float) -> str:
    """Start-up wait for a line of a child's log (a bench, not a test: polling is fine)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = re.search(pattern, log.read_text(errors="replace"))
        if m:
            return m.group(0)
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    raise RuntimeError(f"no {pattern!r} in {log}:\n{log.read_text(errors='replace')[-2000:]}")


# ---------------------------------------------------------------- child: ping / echo / sim


def _check_clocks() -> None:
    """LatestSample stamps arrivals with monotonic_ns; the probes use perf_counter_ns."""
    mono, perf = (time.get_clock_info(c).implementation for c in ("monotonic", "perf_counter"))
    if mono != perf:
        raise RuntimeError(f"monotonic ({mono}) and perf_counter ({perf}) are not one clock")


def _latest(session: Any, key: str, handler: str) -> tuple[Any, Any]:
    """A :class:`LatestSample` fed by ``key``: through zenoh's callback thread (``indirect``,
    zenoh-python's default, as in every service) or straight from its network thread."""
    import zenoh

    from pvf.zenoh_session import LatestSample

    latest = LatestSample()
    cb = zenoh.handlers.Callback(latest.on_sample, indirect=handler != "direct")
    return session.declare_subscriber(key, cb), latest


def child_ping(
    endpoint: str, mode: str, handler: str, paced: bool, seconds: float, out: Path
) -> None:
    """Ping ``bench/ping`` (``PAYLOAD_B`` B) for ``seconds`` [s] after 200 warm-up pings,
    waiting up to 2 ms for each echo; write the round trips [ns] and CPU [s] to ``out``."""
    from pvf.zenoh_session import (
        declare_control_publisher,
        loopback_client_settings,
        loopback_router_settings,
        open_session,
    )

    _check_clocks()
    port = int(endpoint.rsplit(":", 1)[1])
    settings = (
        loopback_router_settings(port) if mode == "router" else loopback_client_settings(port)
    )
    with open_session(settings) as s:
        pub = declare_control_publisher(s, "bench/ping")
        sub, latest = _latest(s, "bench/pong", "direct" if handler == "direct" else "indirect")
        print("READY", flush=True)
        pad = bytes(PAYLOAD_B - 8)
        cb: list[int] = []
        wake: list[int] = []
        lost, seq, n_warm, n = 0, 0, 200, round(seconds * 1000)
        deadline_s = time.monotonic() + 30.0
        while latest.wait_take(0.05) is None:  # until the echo is there
            if time.monotonic() > deadline_s:
                raise RuntimeError("no echo within 30 s")
            pub.put(bytes(PAYLOAD_B))
        next_t = time.perf_counter()
        while seq < n_warm + n:
            seq += 1
            if seq == n_warm + 1:
                print("TIMING", flush=True)
                cpu0 = time.process_time()
            t0 = time.perf_counter_ns()
            pub.put(seq.to_bytes(8, "little") + pad)
            while True:  # skip late echoes of earlier pings
                item = latest.wait_take(max(0.0, 0.002 - (time.perf_counter_ns() - t0) * 1e-9))
                if item is None or int.from_bytes(item.payload[:8], "little") == seq:
                    break
            t1 = time.perf_counter_ns()
            if seq <= n_warm:
                pass
            elif item is None:
                lost += 1
            else:
                cb.append(item.received_ns - t0)  # monotonic_ns is perf_counter_ns here
                wake.append(t1 - t0)
            if paced:
                next_t = max(next_t + 0.001, time.perf_counter())
                time.sleep(max(0.0, next_t - time.perf_counter()))  # pace at 1 kHz, no spin
        cpu_s = time.process_time() - cpu0
        sub.undeclare()
    out.write_text(json.dumps({"cb": cb, "wake": wake, "lost": lost, "sent": n, "cpu_s": cpu_s}))


def child_echo(endpoint: str, handler: str) -> None:
    """Echo ``bench/ping`` back on ``bench/pong`` until SIGTERM."""
    import zenoh

    from pvf.zenoh_session import (
        declare_control_publisher,
        loopback_client_settings,
        open_session,
    )

    with open_session(loopback_client_settings(int(endpoint.rsplit(":", 1)[1]))) as s:
        pub = declare_control_publisher(s, "bench/pong")
        if handler == "ring":
            ring = s.declare_subscriber("bench/ping", zenoh.handlers.RingChannel(1))
            while True:  # SIGTERM ends it
                pub.put(ring.recv().payload.to_bytes())
        _, latest = _latest(s, "bench/ping", handler)
        while True:
            item = latest.wait_take(0.5)
            if item is not None:
                pub.put(item.payload)


def child_sim(endpoint: str, scenario: str, seconds: float, out: Path) -> None:
    """``pvf sim --realtime`` (built as pvf/cli/sim.py does) with latency probes.

    Arrivals of servo_jp / servo_jf are logged inside the sim's own inbox callback
    (``LatestSample.put``, patched in this process only), so the probe adds no subscriber
    and no Python callback; the VF and trocar streams go to native FIFO channels.
    """
    import zenoh

    from hal.crtk.codec import decode_joint_state
    from hal.mujoco.runner import SimRunner
    from hal.mujoco.scenario import load_scenario
    from hal.mujoco.zenoh_server import SimServer
    from pvf.cli.common import keys_for, namespace_default, router_settings
    from pvf.messages import FixtureCommandMsg, TrocarState, decode
    from pvf.zenoh_session import LatestSample, ReceivedSample

    _check_clocks()
    sc = load_scenario(scenario)
    runner = SimRunner(sc)
    keys = keys_for(namespace_default())
    published: list[tuple[int, int]] = []
    arrivals: list[ReceivedSample] = []
    watched = {keys.psm.servo_jp: "jp", keys.mtm.servo_jf: "jf"}
    put = LatestSample.put

    def logging_put(self: LatestSample, item: ReceivedSample) -> None:
        if item.key_expr in watched:
            arrivals.append(item)
        put(self, item)

    LatestSample.put = logging_put  # type: ignore[method-assign]

    def probe(stamp_ns: int) -> None:
        published.append((stamp_ns, time.perf_counter_ns()))

    server = SimServer(runner, router_settings(endpoint), keys, lockstep=False, probe=probe)
    with server:
        sess = server.node.session
        fifo = {
            name: sess.declare_subscriber(key, zenoh.handlers.FifoChannel(1 << 17))
            for name, key in (("vf", keys.pvf.vf_command), ("trocar", keys.pvf.trocar_state))
        }
        print("sim: listening", flush=True)
        missing = server.wait_for_services(("master", "slave", "trocar_sensor", "vf_engine"), 60)
        if missing:
            raise RuntimeError(f"services not alive: {missing}")
        print("sim: ticking", flush=True)
        stats = server.run(round(seconds / sc.dt_s))
        stamps: dict[str, list[float]] = {}
        for name, sub in fifo.items():
            ts: list[float] = []
            while (smp := sub.try_recv()) is not None:
                raw = smp.payload.to_bytes()
                msg = decode(FixtureCommandMsg, raw) if name == "vf" else decode(TrocarState, raw)
                ts.append(msg.t_s)
            stamps[name] = ts
            sub.undeclare()
    timing = server.timing
    t_pub = dict(published[WARMUP_TICKS:])
    result: dict[str, object] = {
        "ticks": stats.ticks,
        "wall_s": stats.wall_s,
        "watchdog_holds": stats.watchdog_holds,
        "jitter_p50_s": timing.jitter_p50_s,
        "jitter_p99_s": timing.jitter_p99_s,
        "jitter_max_s": timing.jitter_max_s,
        "misses": timing.deadline_misses,
        "periods": timing.periods,
    }
    first: dict[str, dict[int, int]] = {"jp": {}, "jf": {}}
    for item in arrivals:
        stamp = decode_joint_state(item.payload).stamp_ns
        first[watched[item.key_expr]].setdefault(stamp, item.received_ns)
    for name, arrived in first.items():
        lat = [arrived[k] - t for k, t in t_pub.items() if k in arrived]
        result[name] = lat
        result[f"{name}_answered"] = len(lat) / max(len(t_pub), 1)
    t_warm, t_end = WARMUP_TICKS * sc.dt_s, stats.ticks * sc.dt_s
    for name, ts in stamps.items():  # states and commands per simulated second
        result[f"{name}_hz"] = sum(t_warm <= t < t_end for t in ts) / (t_end - t_warm)
    out.write_text(json.dumps(result))
