"""CPU accounting of the bench's processes, from ``/proc`` (Linux only).

CPU time [s] per thread of a process (summed by thread name) and of the whole machine,
and from them: each child's CPU use [% of one core] over a wall-clock window, and its CPU
[µs] per simulated tick over a lockstep run, with what every other process took beside.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from pathlib import Path
from typing import Any

from latency_children import WARMUP_TICKS

CLK_TCK = os.sysconf("SC_CLK_TCK")


def thread_cpu_s(pid: int) -> dict[str, float]:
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


def machine_busy_s() -> float:
    """CPU time [s] the whole machine spent busy (all cores, from /proc/stat)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields[:8]) - fields[3] - fields[4]) / CLK_TCK  # minus idle and iowait


def cpu_window(procs: dict[str, subprocess.Popen[bytes]], wait_s: float) -> dict[str, dict]:
    """CPU use [% of one core] of each process (by thread name) over the next ``wait_s``,
    and of everything else on the machine (``others``)."""
    t0, busy0 = time.monotonic(), machine_busy_s()
    a = {n: thread_cpu_s(p.pid) for n, p in procs.items()}
    time.sleep(wait_s)
    b = {n: thread_cpu_s(p.pid) for n, p in procs.items()}
    dt, busy = time.monotonic() - t0, machine_busy_s() - busy0
    use = {n: {k: 100 * (v - a[n].get(k, 0.0)) / dt for k, v in b[n].items()} for n in procs}
    mine = sum(sum(threads.values()) for threads in use.values())
    use["others"] = {"all": max(0.0, 100 * busy / dt - mine)}
    return use


def cpu_per_tick(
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
            cpu = {n: thread_cpu_s(p.pid) for n, p in procs.items()}
            samples.append((time.monotonic(), tick, machine_busy_s(), time.process_time(), cpu))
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
