"""Loop latency of the whole system, services as processes on loopback (SPEC §6, §8).

    python bench/loop_latency.py [--seconds 15] [--lockstep-seconds 10] [--rtt-seconds 3]
                                 [--profile] [--fifo sim|all|ranked]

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
perturbs it); ``--fifo sim|all|ranked`` runs the sim (and the services) under SCHED_FIFO, an
experiment that needs root; ``ranked`` gives the services rate-monotonic priorities.
The first 0.5 s of a run are left out (subscriptions settling). Every child runs in its
own process group and is killed on exit. On 2 cores the figures depend on whatever else
runs: the load average and the CPU taken by other processes are printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import argparse
import atexit
import json
import re
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from latency_children import (
    FIFO_RANKED,
    FIFO_SERVICES,
    FIFO_SIM,
    SERVICES,
    child_echo,
    child_ping,
    child_sim,
    fifo_priority,
    kill_children,
    pvf_cmd,
    spawn,
    wait_log,
)
from latency_cpu import cpu_per_tick, cpu_window, machine_busy_s, thread_cpu_s
from latency_report import pct, report


def _me(*args: str) -> list[str]:
    """This script with ``args``: the children run as ``--child ...`` of the file that has
    the dispatch (:func:`main`), not of the module defining them."""
    return [sys.executable, str(Path(__file__).resolve()), *args]


# ---------------------------------------------------------------- phases (parent)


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
            router = spawn(pvf_cmd("router", "--listen", ep), tmp / "router.log")
            wait_log(tmp / "router.log", "listening", router, 20)
        mode = "client" if three else "router"
        ping_args = ("--child", "ping", ep, mode, handler, paced, str(seconds), str(out))
        ping = spawn(_me(*ping_args), tmp / "ping.log")
        wait_log(tmp / "ping.log", "READY", ping, 20)
        echo = spawn(_me("--child", "echo", ep, handler), tmp / "echo.log")
        wait_log(tmp / "ping.log", "TIMING", ping, 40)
        echo0 = sum(thread_cpu_s(echo.pid).values())
        ping.wait(timeout=seconds + 30)
        echo_cpu_s = sum(thread_cpu_s(echo.pid).values()) - echo0
        kill_children()
        r = json.loads(out.read_text())
        results[label] = {
            "cb": pct(r["cb"]),
            "wake": pct(r["wake"]),
            "lost": r["lost"],
            "cpu_us": 1e6 * (r["cpu_s"] + echo_cpu_s) / r["sent"],  # both ends, all threads
        }
    return results


def phase_realtime(tmp: Path, seconds: float, scenario: str, profile: bool, fifo: str) -> dict:
    from pvf.zenoh_session import free_loopback_port

    ep = f"tcp/127.0.0.1:{free_loopback_port()}"
    out = tmp / "realtime.json"
    sim_cmd = _me("--child", "sim", ep, scenario, str(seconds), str(out))
    sim = spawn(sim_cmd, tmp / "rt_sim.log", fifo_priority(fifo, "sim"))
    wait_log(tmp / "rt_sim.log", "sim: listening", sim, 60)
    procs = {"sim": sim}
    for s in SERVICES:
        extra = ("--scenario", scenario) if s == "slave" else ()
        cmd = pvf_cmd(s, "--connect", ep, *extra)
        procs[s] = spawn(cmd, tmp / f"rt_{s}.log", fifo_priority(fifo, s))
    wait_log(tmp / "rt_sim.log", "sim: ticking", sim, 60)
    time.sleep(1.0)
    window = max(1.0, seconds - 2.5)
    spies = []
    if profile:
        spy = Path(sys.executable).with_name("py-spy")
        for name in ("sim", "slave", "master"):
            cmd = [str(spy), "record", "-p", str(procs[name].pid), "-d", str(int(window))]
            cmd += ["-f", "raw", "-o", str(tmp / f"spy_{name}.txt"), "--nonblocking"]
            spies.append(spawn(cmd, tmp / f"spy_{name}.log"))
    cpu = cpu_window(procs, window)
    for spy_proc in spies:
        spy_proc.wait(timeout=30)
    sim.wait(timeout=seconds + 60)
    kill_children()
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
    sim = spawn(pvf_cmd("sim", *args), tmp / "ls_sim.log", fifo_priority(fifo, "sim"))
    wait_log(tmp / "ls_sim.log", "listening on", sim, 60)
    procs = {"sim": sim}
    for s in SERVICES:
        extra = ("--scenario", scenario) if s == "slave" else ()
        cmd = pvf_cmd(s, "--lockstep", "--connect", ep, *extra)
        procs[s] = spawn(cmd, tmp / f"ls_{s}.log", fifo_priority(fifo, s))
    cpu = cpu_per_tick(sim, procs, ep)
    kill_children()
    m = _DONE.search((tmp / "ls_sim.log").read_text())
    if m is None:
        raise RuntimeError(f"lockstep sim failed:\n{(tmp / 'ls_sim.log').read_text()[-2000:]}")
    sc = load_scenario(scenario)
    with SimRunner(sc) as runner:
        n = round(sim_seconds / sc.dt_s)
        t0, busy0, self0 = time.perf_counter(), machine_busy_s(), time.process_time()
        runner.run_lockstep(n)
        bare_wall = time.perf_counter() - t0
        bare_others = machine_busy_s() - busy0 - (time.process_time() - self0)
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
        choices=("sim", "all", "ranked"),
        default="",
        help=f"experiment (root): SCHED_FIFO {FIFO_SIM} for the sim, and {FIFO_SERVICES} for "
        f"the services with 'all'; 'ranked': {FIFO_RANKED}",
    )
    args = parser.parse_args()
    load = os.getloadavg()
    atexit.register(kill_children)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    tmp = Path(tempfile.mkdtemp(prefix="pvf_loop_latency_"))
    rtt = phase_rtt(tmp, args.rtt_seconds)
    rt = phase_realtime(tmp, args.seconds, args.scenario, args.profile, args.fifo)
    ls = phase_lockstep(tmp, args.lockstep_seconds, args.scenario, args.fifo)
    report(load, args.fifo, rtt, rt, ls, tmp)


if __name__ == "__main__":
    main()
