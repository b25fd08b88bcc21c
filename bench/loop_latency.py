"""Loop latency of the whole system, services as processes on loopback (SPEC §6, §8).

    python bench/loop_latency.py [--seconds 15] [--lockstep-seconds 10] [--rtt-seconds 3]
                                 [--profile] [--fifo sim|all]

1. Raw Zenoh round trip, 200 B, paced at 1 kHz (the reference): a router process pings, a
   client process echoes from a :class:`LatestSample` hand-off (zenoh's callback thread →
   condition → control thread → put), as every service does; the echo's arrival is stamped
   in the router's callback, as the sim stamps commands. Variants: back to back (no idle
   between pings), ``Callback(indirect=False)`` at both ends, an echo blocking on a native
   ``RingChannel(1)``, and router + two clients. CPU per trip: both processes, all threads.
2. Real time (the simulator as ``pvf sim --realtime`` builds it, plus ``pvf master|slave|
   trocar|vf``, each its own process): master → slave command latency, from the sim putting
   MTMR/measured_js of tick k (``SimServer(probe=...)``) to the sim's callback receiving
   PSM1/servo_jp stamped k, i.e. the reference round trip plus the slave's work; likewise
   MTMR/servo_jf (the master's loop); the sim's RealTimeClock jitter and deadline misses;
   the share of ticks each loop answered; CPU use per process and thread while ticking.
3. Lockstep: real-time factor of ``pvf sim`` + the four services (``--lockstep``) over a
   fixed simulated time, against bare ``SimRunner.run_lockstep`` (no controller) in this
   process; CPU per simulated tick of every process, hence the CPU-bound ceiling.

``--profile`` adds py-spy profiles of sim, slave and master during the real-time run (it
perturbs it); ``--fifo sim|all`` runs the sim (and the services) under SCHED_FIFO, an
experiment that needs root.
The first 0.5 s of a run are left out (subscriptions settling). Every child runs in its
own process group and is killed on exit. On 2 cores the figures depend on whatever else
runs: the load average and the CPU taken by other processes are printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import argparse
import atexit
import contextlib
import json
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

PAYLOAD_B = 200
WARMUP_TICKS = 500
# --fifo: SCHED_FIFO priorities, above every normal process (the kernel's RT throttling
# stays on); the simulator, standing in for the dVRK's hardware loop, above the services.
FIFO_SERVICES, FIFO_SIM = 10, 11
SERVICES = ("master", "slave", "trocar", "vf")
CLK_TCK = os.sysconf("SC_CLK_TCK")
_children: list[subprocess.Popen[bytes]] = []


# ---------------------------------------------------------------- children


def _kill_children() -> None:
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


def _spawn(args: list[str], log: Path, fifo: int = 0) -> subprocess.Popen[bytes]:
    """Start a child in its own process group (``fifo`` > 0: that SCHED_FIFO priority, for
    all its threads)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")

    def realtime() -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))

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


def _pvf(*args: str) -> list[str]:
    exe = Path(sys.executable).with_name("pvf")
    return [str(exe), *args] if exe.exists() else [sys.executable, "-m", "pvf.cli.main", *args]


def _me(*args: str) -> list[str]:
    return [sys.executable, str(Path(__file__).resolve()), *args]


def _wait_log(log: Path, pattern: str, proc: subprocess.Popen[bytes], timeout_s: float) -> str:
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


def _cpu_s(pid: int) -> dict[str, float]:
    """CPU time [s] of each thread of ``pid``, summed by thread name (``main``: the main
    thread; other Python threads, e.g. zenoh's callback thread, keep the process name)."""
    out: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        key = "main" if task.name == str(pid) else re.sub(r"-?\d+$", "", name) or name
        out[key] = out.get(key, 0.0) + (int(fields[11]) + int(fields[12])) / CLK_TCK
    return out


def _busy_s() -> float:
    """CPU time [s] the whole machine spent busy (all cores, from /proc/stat)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields[:8]) - fields[3] - fields[4]) / CLK_TCK  # minus idle and iowait


def _cpu_window(procs: dict[str, subprocess.Popen[bytes]], wait_s: float) -> dict[str, dict]:
    """CPU use [% of one core] of each process (by thread name) over the next ``wait_s``,
    and of everything else on the machine (``others``)."""
    t0, busy0, a = time.monotonic(), _busy_s(), {n: _cpu_s(p.pid) for n, p in procs.items()}
    time.sleep(wait_s)
    b = {n: _cpu_s(p.pid) for n, p in procs.items()}
    dt, busy = time.monotonic() - t0, _busy_s() - busy0
    use = {n: {k: 100 * (v - a[n].get(k, 0.0)) / dt for k, v in b[n].items()} for n in procs}
    mine = sum(sum(threads.values()) for threads in use.values())
    use["others"] = {"all": max(0.0, 100 * busy / dt - mine)}
    return use


def _cpu_per_tick(
    sim: subprocess.Popen[bytes], procs: dict[str, subprocess.Popen[bytes]], endpoint: str
) -> dict[str, Any]:
    """Wait for ``sim``; meanwhile follow its ticks (``pvf/sim/tick``, from a client of its
    router) and sample CPU every 0.25 s. Returns each process's CPU [µs] per simulated tick
    (by thread name) and everyone else's CPU [% of one core], over the ticks past warm-up."""
    import zenoh

    from pvf.cli.common import keys_for, namespace_default
    from pvf.messages import SimTick, decode
    from pvf.zenoh_session import loopback_client_settings, open_session

    key = keys_for(namespace_default()).pvf.sim_tick
    samples: list[tuple[float, int, float, float, dict[str, dict[str, float]]]] = []
    tick = -1
    with open_session(loopback_client_settings(int(endpoint.rsplit(":", 1)[1]))) as s:
        sub = s.declare_subscriber(key, zenoh.handlers.RingChannel(1))
        while sim.poll() is None:
            time.sleep(0.25)
            if (smp := sub.try_recv()) is not None:
                tick = decode(SimTick, smp.payload.to_bytes()).tick
            if sim.poll() is not None:
                break  # its /proc entries may be gone
            cpu = {n: _cpu_s(p.pid) for n, p in procs.items()}
            samples.append((time.monotonic(), tick, _busy_s(), time.process_time(), cpu))
        sub.undeclare()
    ticking = [x for x in samples if x[1] >= WARMUP_TICKS]
    if len(ticking) < 2 or ticking[-1][1] <= ticking[0][1]:
        return {"per_tick_us": {}, "others": float("nan")}
    (t0, k0, busy0, me0, c0), (t1, k1, busy1, me1, c1) = ticking[0], ticking[-1]
    per_tick = {
        n: {th: 1e6 * (v - c0[n].get(th, 0.0)) / (k1 - k0) for th, v in c1[n].items()}
        for n in procs
    }
    ours = (me1 - me0) + sum(sum(c1[n].values()) - sum(c0[n].values()) for n in procs)
    return {"per_tick_us": per_tick, "others": max(0.0, 100 * (busy1 - busy0 - ours) / (t1 - t0))}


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


# ---------------------------------------------------------------- phases (parent)


def _pct(ns: list[int]) -> tuple[float, float]:
    if not ns:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(np.asarray(ns) * 1e-3, [50.0, 99.0])
    return float(p50), float(p99)


def phase_rtt(tmp: Path, seconds: float) -> dict[str, dict]:
    from pvf.zenoh_session import free_loopback_port

    results: dict[str, dict[str, Any]] = {}
    for label, handler, three, paced in (
        ("router ↔ client, LatestSample echo (reference)", "indirect", False, "paced"),
        ("  same, back to back (no idle between pings)", "indirect", False, "hot"),
        ("  same, callbacks indirect=False (both ends)", "direct", False, "paced"),
        ("  same, echo from a native RingChannel(1)", "ring", False, "paced"),
        ("client → router → client, LatestSample echo", "indirect", True, "paced"),
    ):
        ep = f"tcp/127.0.0.1:{free_loopback_port()}"
        out = tmp / f"rtt_{len(results)}.json"
        if three:
            router = _spawn(_pvf("router", "--listen", ep), tmp / "router.log")
            _wait_log(tmp / "router.log", "listening", router, 20)
        mode = "client" if three else "router"
        ping_args = ("--child", "ping", ep, mode, handler, paced, str(seconds), str(out))
        ping = _spawn(_me(*ping_args), tmp / "ping.log")
        _wait_log(tmp / "ping.log", "READY", ping, 20)
        echo = _spawn(_me("--child", "echo", ep, handler), tmp / "echo.log")
        _wait_log(tmp / "ping.log", "TIMING", ping, 40)
        echo0 = sum(_cpu_s(echo.pid).values())
        ping.wait(timeout=seconds + 30)
        echo_cpu_s = sum(_cpu_s(echo.pid).values()) - echo0
        _kill_children()
        r = json.loads(out.read_text())
        results[label] = {
            "cb": _pct(r["cb"]),
            "wake": _pct(r["wake"]),
            "lost": r["lost"],
            "cpu_us": 1e6 * (r["cpu_s"] + echo_cpu_s) / r["sent"],  # both ends, all threads
        }
    return results


def phase_realtime(tmp: Path, seconds: float, scenario: str, profile: bool, fifo: str) -> dict:
    from pvf.zenoh_session import free_loopback_port

    ep = f"tcp/127.0.0.1:{free_loopback_port()}"
    out = tmp / "realtime.json"
    sim_cmd = _me("--child", "sim", ep, scenario, str(seconds), str(out))
    sim = _spawn(sim_cmd, tmp / "rt_sim.log", FIFO_SIM if fifo else 0)
    _wait_log(tmp / "rt_sim.log", "sim: listening", sim, 60)
    procs = {"sim": sim}
    for s in SERVICES:
        extra = ("--scenario", scenario) if s == "slave" else ()
        cmd = _pvf(s, "--connect", ep, *extra)
        procs[s] = _spawn(cmd, tmp / f"rt_{s}.log", FIFO_SERVICES if fifo == "all" else 0)
    _wait_log(tmp / "rt_sim.log", "sim: ticking", sim, 60)
    time.sleep(1.0)
    window = max(1.0, seconds - 2.5)
    spies = []
    if profile:
        spy = Path(sys.executable).with_name("py-spy")
        for name in ("sim", "slave", "master"):
            cmd = [str(spy), "record", "-p", str(procs[name].pid), "-d", str(int(window))]
            cmd += ["-f", "raw", "-o", str(tmp / f"spy_{name}.txt"), "--nonblocking"]
            spies.append(_spawn(cmd, tmp / f"spy_{name}.log"))
    cpu = _cpu_window(procs, window)
    for spy_proc in spies:
        spy_proc.wait(timeout=30)
    sim.wait(timeout=seconds + 60)
    _kill_children()
    if not out.exists():
        raise RuntimeError(f"real-time sim failed:\n{(tmp / 'rt_sim.log').read_text()[-2000:]}")
    r = json.loads(out.read_text())
    r["cpu"] = cpu
    return r


_DONE = re.compile(r"(\d+) ticks, (\d+) lockstep timeouts.*?([\d.]+) s wall \(([\d.]+)× real time")


def phase_lockstep(tmp: Path, sim_seconds: float, scenario: str, fifo: str) -> dict:
    from hal.mujoco.runner import SimRunner
    from hal.mujoco.scenario import load_scenario
    from pvf.zenoh_session import free_loopback_port

    ep = f"tcp/127.0.0.1:{free_loopback_port()}"
    args = ("--duration", str(sim_seconds), "--listen", ep, "--scenario", scenario)
    sim = _spawn(_pvf("sim", *args), tmp / "ls_sim.log", FIFO_SIM if fifo else 0)
    _wait_log(tmp / "ls_sim.log", "listening on", sim, 60)
    procs = {"sim": sim}
    for s in SERVICES:
        extra = ("--scenario", scenario) if s == "slave" else ()
        cmd = _pvf(s, "--lockstep", "--connect", ep, *extra)
        procs[s] = _spawn(cmd, tmp / f"ls_{s}.log", FIFO_SERVICES if fifo == "all" else 0)
    cpu = _cpu_per_tick(sim, procs, ep)
    _kill_children()
    m = _DONE.search((tmp / "ls_sim.log").read_text())
    if m is None:
        raise RuntimeError(f"lockstep sim failed:\n{(tmp / 'ls_sim.log').read_text()[-2000:]}")
    sc = load_scenario(scenario)
    with SimRunner(sc) as runner:
        n = round(sim_seconds / sc.dt_s)
        t0, busy0, self0 = time.perf_counter(), _busy_s(), time.process_time()
        runner.run_lockstep(n)
        bare_wall = time.perf_counter() - t0
        bare_others = _busy_s() - busy0 - (time.process_time() - self0)
    return {
        "ticks": int(m[1]),
        "timeouts": int(m[2]),
        "wall_s": float(m[3]),
        "rtf": float(m[4]),
        "bare_rtf": n * sc.dt_s / bare_wall,
        "cpu_per_tick_us": cpu["per_tick_us"],
        "others": cpu["others"],
        "bare_others": max(0.0, 100 * bare_others / bare_wall),
    }


# ---------------------------------------------------------------- report


_IDLE_LEAVES = ("Thread.run ", "Condition.wait ", "Condition.wait_for ", "Event.wait ")


def _spy_top(path: Path, n: int = 7) -> str:
    """Busiest leaf lines of a py-spy raw profile. Threads parked in native code (zenoh's
    callback thread) or waiting on a condition are sampled as active: left out."""
    leaf: Counter[str] = Counter()
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frame = stack.rsplit(";", 1)[-1]
        if count.isdigit() and not frame.startswith(_IDLE_LEAVES):
            m = re.match(r"(\S+) \((?:.*/)?([^/]+):(\d+)\)", frame)
            leaf[f"{m[1]} ({m[2]}:{m[3]})" if m else frame] += int(count)
    total = sum(leaf.values()) or 1
    return ", ".join(f"{f} {100 * c / total:.0f} %" for f, c in leaf.most_common(n))


def _table(title: str, *cols: str) -> Any:
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for i, col in enumerate(cols):
        t.add_column(col, justify="left" if i == 0 or col == "" else "right")
    return t


def _ok(good: bool) -> str:
    return "[green]meets[/]" if good else "[red]MISSES[/]"


def report(load: tuple[float, ...], fifo: str, rtt: dict, rt: dict, ls: dict, tmp: Path) -> None:
    from rich.console import Console

    con = Console(width=120)
    con.print(
        f"load average at start: {' '.join(f'{v:.2f}' for v in load)}, {os.cpu_count()} cores"
    )
    sched = {"": "default (CFS)", "sim": f"sim SCHED_FIFO {FIFO_SIM}, services CFS"}
    sched["all"] = f"sim SCHED_FIFO {FIFO_SIM}, services SCHED_FIFO {FIFO_SERVICES}"
    con.print(f"scheduling of the sim and services: {sched[fifo]}")
    t = _table(
        "1. raw Zenoh round trip, 200 B at 1 kHz [µs]",
        *("path", "p50 callback", "p99 callback", "p50 woken", "p99 woken", "lost"),
        "CPU µs/trip",
    )
    for label, r in rtt.items():
        figures = (f"{v:.0f}" for v in (*r["cb"], *r["wake"]))
        t.add_row(label, *figures, str(r["lost"]), f"{r['cpu_us']:.0f}")
    con.print(t)
    ref50, ref99 = next(iter(rtt.values()))["cb"]

    t = _table(
        "2. real time: pvf sim --realtime + 4 services", "figure", "value", "ratio", "target", ""
    )
    jp50, jp99 = _pct(rt["jp"])
    jf50, jf99 = _pct(rt["jf"])
    miss = rt["misses"] / max(rt["periods"], 1)
    jit50, jit99, jitmax = (rt[k] * 1e6 for k in ("jitter_p50_s", "jitter_p99_s", "jitter_max_s"))
    rows = (
        (
            "master→slave p50 [µs]",
            f"{jp50:.0f}",
            f"{jp50 / ref50:.1f}× RTT",
            "< 150",
            _ok(jp50 < 150),
        ),
        (
            "master→slave p99 [µs]",
            f"{jp99:.0f}",
            f"{jp99 / ref99:.1f}× RTT",
            "< 500",
            _ok(jp99 < 500),
        ),
        ("MTM js→servo_jf p50 [µs]", f"{jf50:.0f}", f"{jf50 / ref50:.1f}× RTT", "", ""),
        ("MTM js→servo_jf p99 [µs]", f"{jf99:.0f}", f"{jf99 / ref99:.1f}× RTT", "", ""),
        ("period jitter p50 [µs]", f"{jit50:.0f}", "", "", ""),
        ("period jitter p99 [µs]", f"{jit99:.0f}", "", "< 200", _ok(jit99 < 200)),
        ("period jitter max [µs]", f"{jitmax:.0f}", "", "", ""),
        (
            "deadline misses",
            f"{100 * miss:.2f} %",
            f"{rt['misses']}/{rt['periods']}",
            "< 0.1 %",
            _ok(miss < 1e-3),
        ),
        ("slave: ticks answered", f"{100 * rt['jp_answered']:.1f} %", "", "100 %", ""),
        ("master: ticks answered", f"{100 * rt['jf_answered']:.1f} %", "", "100 %", ""),
        ("VF commands per sim s", f"{rt['vf_hz']:.0f}", "", "200", ""),
        ("trocar states per sim s", f"{rt['trocar_hz']:.0f}", "", "200", ""),
        ("sim watchdog holds", str(rt["watchdog_holds"]), f"of {rt['ticks']} ticks", "0", ""),
    )
    for row in rows:
        t.add_row(*row)
    con.print(t)

    t = _table("3. lockstep: pvf sim + 4 services", "figure", "value", "ratio", "target", "")
    bare_us = 1e3 / ls["bare_rtf"]
    t.add_row(
        "bare SimRunner.run_lockstep",
        f"{ls['bare_rtf']:.1f}× real time",
        "1",
        "≥ 20×",
        _ok(ls["bare_rtf"] >= 20),
    )
    t.add_row(
        f"whole system ({ls['ticks']} ticks)",
        f"{ls['rtf']:.2f}× real time",
        f"{ls['rtf'] / ls['bare_rtf']:.3f}× bare",
        "≥ 2×",
        _ok(ls["rtf"] >= 2),
    )
    t.add_row(
        "wall per tick [µs]",
        f"{1e3 / ls['rtf']:.0f}",
        f"{1e3 / ls['rtf'] / bare_us:.0f}× bare",
        "≤ 500",
        "",
    )
    cpu_tick = {n: sum(th.values()) for n, th in ls["cpu_per_tick_us"].items()}
    total = sum(cpu_tick.values())
    t.add_row(
        "CPU per tick, all processes [µs]", f"{total:.0f}", f"{total / bare_us:.0f}× bare", "", ""
    )
    t.add_row(
        "→ CPU-bound ceiling on 2 cores",
        f"{2e3 / total:.2f}× real time" if total else "",
        "",
        "",
        "",
    )
    t.add_row("lockstep timeouts", str(ls["timeouts"]), "", "0", "")
    con.print(t)

    t = _table(
        "CPU by process (all threads)",
        "process",
        "real time [% core]",
        "busiest threads",
        "lockstep [µs/tick]",
        "busiest threads",
    )

    def top(threads: dict[str, float]) -> str:
        best = sorted(threads.items(), key=lambda kv: -kv[1])[:4]
        return ", ".join(f"{k} {v:.0f}" for k, v in best if v >= 0.5)

    for name in ("sim", *SERVICES, "others"):
        a, b = rt["cpu"].get(name, {}), ls["cpu_per_tick_us"].get(name, {})
        lockstep = (
            f"{sum(b.values()):.0f}"
            if b
            else f"{ls['others']:.0f} % core"
            if name == "others"
            else ""
        )
        t.add_row(name, f"{sum(a.values()):.0f}", top(a), lockstep, top(b))
    con.print(t)
    for name in ("sim", "slave", "master"):
        spy = tmp / f"spy_{name}.txt"
        if spy.exists():
            con.print(f"py-spy {name}: {_spy_top(spy)}")
    busy = max(rt["cpu"]["others"]["all"], ls["others"], ls["bare_others"])
    if busy > 15:
        con.print(
            f"[yellow]warning: other processes used up to {busy:.0f} % of a core during the "
            "runs: the figures above are perturbed; rerun on a quiet machine[/]"
        )
    con.print(f"load average at end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    con.print(f"(children's logs in {tmp})")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        kind, *rest = sys.argv[2:]
        if kind == "ping":
            ep, mode, handler, paced, seconds, out = rest
            child_ping(ep, mode, handler, paced == "paced", float(seconds), Path(out))
        elif kind == "echo":
            child_echo(rest[0], rest[1])
        else:
            child_sim(rest[0], rest[1], float(rest[2]), Path(rest[3]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="real-time run [s]")
    parser.add_argument("--lockstep-seconds", type=float, default=10.0, help="simulated [s]")
    parser.add_argument("--rtt-seconds", type=float, default=3.0, help="per round-trip row [s]")
    parser.add_argument("--scenario", default="default")
    parser.add_argument(
        "--profile", action="store_true", help="py-spy the real-time run (perturbs it)"
    )
    parser.add_argument(
        "--fifo",
        choices=("sim", "all"),
        default="",
        help=f"experiment (root): SCHED_FIFO {FIFO_SIM} for the sim, and {FIFO_SERVICES} for "
        "the services with 'all'",
    )
    args = parser.parse_args()
    load = os.getloadavg()
    atexit.register(_kill_children)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    tmp = Path(tempfile.mkdtemp(prefix="pvf_loop_latency_"))
    rtt = phase_rtt(tmp, args.rtt_seconds)
    rt = phase_realtime(tmp, args.seconds, args.scenario, args.profile, args.fifo)
    ls = phase_lockstep(tmp, args.lockstep_seconds, args.scenario, args.fifo)
    report(load, args.fifo, rtt, rt, ls, tmp)


if __name__ == "__main__":
    main()
