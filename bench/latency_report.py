"""The printed report of ``bench/loop_latency.py``: rich tables of the three phases.

Percentiles [µs] of latency samples, the round-trip, real-time and lockstep tables with
each figure against its target, CPU by process and thread, the busiest lines of the
optional py-spy profiles, and a warning when other processes perturbed the runs.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from latency_children import FIFO_RANKED, FIFO_SERVICES, FIFO_SIM, SERVICES


def pct(ns: list[int]) -> tuple[float, float]:
    """p50 and p99 [µs] of durations ``ns`` [ns] (NaN when there are none)."""
    if not ns:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(np.asarray(ns) * 1e-3, [50.0, 99.0])
    return float(p50), float(p99)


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
    """Print the tables of the three phases' results; ``load``: the load average at start."""
    from rich.console import Console

    con = Console(width=120)
    con.print(
        f"load average at start: {' '.join(f'{v:.2f}' for v in load)}, {os.cpu_count()} cores"
    )
    sched = {"": "default (CFS)", "sim": f"sim SCHED_FIFO {FIFO_SIM}, services CFS"}
    sched["all"] = f"sim SCHED_FIFO {FIFO_SIM}, services SCHED_FIFO {FIFO_SERVICES}"
    sched["ranked"] = f"SCHED_FIFO, rate-monotonic: {FIFO_RANKED}"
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
    jp50, jp99 = pct(rt["jp"])
    jf50, jf99 = pct(rt["jf"])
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
