"""Benchmarks of the VF engine core (SPEC §6): nearest point, curve fit, one core step.

Run ``python bench/vf_core.py``. Every figure is a median (and p99) of
``time.perf_counter_ns`` samples after a warm-up, printed with its ratio to a reference
measured in the same run (or to its SPEC target). Sections are plain functions returning
rows; to add one, write ``def section_x() -> list[Row]`` and append it to ``SECTIONS``.

BLAS runs single-threaded unless OPENBLAS_NUM_THREADS is set: on the 2-core target the
multi-threaded OpenBLAS makes the small matrix work of a fit 5–10× slower and jittery
(auto fit of 200 points: 8 ms median, 32 ms p99 with threads; 1.4 ms without).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gc
import math
import platform
import time
from bisect import bisect_right
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial

import numpy as np

from services.slave.teleop_map import TeleopMap
from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.curve import Curve, fit_curve
from services.vf_engine.io_types import EngineInputs, EngineOutput, Mode
from services.vf_engine.line import LineFixture
from services.vf_engine.synthetic import HandModel, Plan, PlanPoint, run_synthetic

SEED = 20240601
N_NEAREST = 4000  # timed queries per nearest-point variant
N_FIT = 40  # timed fits per size


@dataclass(frozen=True)
class Row:
    section: str
    name: str
    median_us: float
    p99_us: float
    ratio: str = ""  # "speed-up vs reference" or "target" text
    note: str = ""


def timed(fn: Callable[[int], object], n: int, warmup: int = 200) -> np.ndarray:
    """Durations in [µs] of fn(i) for i in range(n), after ``warmup`` untimed calls."""
    for i in range(min(warmup, n)):
        fn(i)
    out = np.empty(n)
    gc.disable()
    try:
        for i in range(n):
            t0 = time.perf_counter_ns()
            fn(i)
            out[i] = (time.perf_counter_ns() - t0) * 1e-3
    finally:
        gc.enable()
    return out


def _stats(samples: np.ndarray) -> tuple[float, float]:
    return float(np.median(samples)), float(np.percentile(samples, 99))


def bench_curve(n_points: int = 200, seed: int = SEED) -> Curve:
    """A 3-D dissection-like path: a 1.2-turn helix of radius 3 cm with 0.1 mm noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.2 * 2.0 * np.pi, n_points)
    pts = np.stack([0.03 * np.cos(t), 0.03 * np.sin(t), 0.004 * t], axis=1)
    return fit_curve(pts + rng.normal(scale=1e-4, size=pts.shape))


class BruteForceNearest:
    """Reference of the same 1e-9 m accuracy: dense sampling, then Newton from the best.

    ``strong=False`` polishes with the Curve's numpy evaluation (what a straightforward
    implementation does); ``strong=True`` with scalar Python floats on the coefficients,
    i.e. the fastest brute force we could write in Python.
    """

    def __init__(self, curve: Curve, samples_per_piece: int = 40, strong: bool = False) -> None:
        self.curve = curve
        self.s = np.linspace(0.0, 1.0, samples_per_piece * curve.n_pieces + 1)
        self.p = np.ascontiguousarray(curve.position(self.s))
        self.strong = strong
        self.breaks = curve.breaks.tolist()
        self.coefs = [tuple(c.T.ravel().tolist()) for c in curve.coefs]  # x0..x3, y0.., z0..

    def __call__(self, x: np.ndarray) -> tuple[float, float]:
        d = self.p - x
        s = float(self.s[int(np.argmin(np.einsum("ij,ij->i", d, d)))])
        return self._polish_scalar(x, s) if self.strong else self._polish_numpy(x, s)

    def _polish_numpy(self, x: np.ndarray, s: float) -> tuple[float, float]:
        for _ in range(20):  # Newton on g'(s) = 0, clamped to [0, 1]
            r = self.curve.position(s) - x
            v = self.curve.d1(s)
            gpp = max(float(v @ v + r @ self.curve.d2(s)), float(v @ v))
            step = float(r @ v) / gpp
            s = min(max(s - step, 0.0), 1.0)
            if abs(step) * math.sqrt(float(v @ v)) < 1e-13:
                break
        return s, float(np.linalg.norm(self.curve.position(s) - x))

    def _polish_scalar(self, x: np.ndarray, s: float) -> tuple[float, float]:
        x0, x1, x2 = x.tolist()
        last = len(self.coefs) - 1
        r2 = 0.0
        for _ in range(20):
            k = min(max(bisect_right(self.breaks, s) - 1, 0), last)
            u = s - self.breaks[k]
            gp = gpp = vv = r2 = 0.0
            for j, xj in enumerate((x0, x1, x2)):
                a0, a1, a2, a3 = self.coefs[k][4 * j : 4 * j + 4]
                r = a0 + u * (a1 + u * (a2 + u * a3)) - xj
                v = a1 + u * (2 * a2 + 3 * u * a3)
                gp += r * v
                vv += v * v
                gpp += r * (2 * a2 + 6 * u * a3)
                r2 += r * r
            step = gp / max(vv + gpp, vv)
            s_new = min(max(s - step, 0.0), 1.0)
            done = abs(s_new - s) * math.sqrt(vv) < 1e-13
            s = s_new
            if done:
                break
        return s, math.sqrt(r2)


def section_nearest() -> list[Row]:
    curve = bench_curve()
    rng = np.random.default_rng(SEED + 1)
    ref = BruteForceNearest(curve)
    strong = BruteForceNearest(curve, strong=True)
    # Tracking: the tool tip 2–3 mm off the curve moving along it at ~0.1 m/s, 1 kHz.
    s_track = np.linspace(0.05, 0.95, N_NEAREST)
    offset = np.array([0.002, -0.001, 0.0015]) + rng.normal(scale=2e-4, size=(N_NEAREST, 3))
    track = curve.position(s_track) + offset
    # Cold: anywhere in the box around the curve (10 mm margin).
    lo, hi = curve.points.min(axis=0) - 0.01, curve.points.max(axis=0) + 0.01
    cold = rng.uniform(lo, hi, size=(N_NEAREST, 3))

    state = {"prev": curve.nearest(track[0])}

    def warm(i: int) -> None:
        state["prev"] = curve.nearest(track[i], state["prev"])

    t_warm = timed(warm, N_NEAREST, warmup=0)
    t_float = timed(lambda i: curve.nearest(track[i], float(s_track[i])), N_NEAREST)
    t_cold = timed(lambda i: curve.nearest(cold[i]), N_NEAREST)
    t_ref_track = timed(lambda i: ref(track[i]), N_NEAREST // 4)
    t_ref_cold = timed(lambda i: ref(cold[i]), N_NEAREST // 4)
    t_strong_track = timed(lambda i: strong(track[i]), N_NEAREST)
    t_strong_cold = timed(lambda i: strong(cold[i]), N_NEAREST)

    probe = np.r_[track[::40], cold[::40]]
    err = max(abs(curve.nearest(x).distance_m - strong(x)[1]) for x in probe)
    r_track, r_cold = np.median(t_ref_track), np.median(t_ref_cold)
    q_track, q_cold = np.median(t_strong_track), np.median(t_strong_cold)
    rows = []
    for name, t, r, q in [
        ("warm: previous result as s0 (tracking)", t_warm, r_track, q_track),
        ("warm: float s0 (Newton + certificate)", t_float, r_track, q_track),
        ("cold: global search (s0=None)", t_cold, r_cold, q_cold),
    ]:
        med, p99 = _stats(t)
        rows.append(Row("nearest", name, med, p99, f"{r / med:.1f}× / {q / med:.1f}×"))
    for name, t in [
        ("ref: sampling + numpy Newton, tracking", t_ref_track),
        ("ref: sampling + numpy Newton, cold", t_ref_cold),
        ("strong ref: sampling + scalar Newton, tracking", t_strong_track),
        ("strong ref: sampling + scalar Newton, cold", t_strong_cold),
    ]:
        med, p99 = _stats(t)
        rows.append(Row("nearest", name, med, p99, "reference"))
    rows.append(
        Row("nearest", f"{curve.n_pieces} pieces, {strong.s.size} samples", math.nan, math.nan,
            "", f"max |ours − strong ref| = {err:.1e} m; ratios: vs ref / vs strong ref")
    )  # fmt: skip
    return rows


def _fit_once(pts: np.ndarray, smoothing: str, _i: int) -> Curve:
    return fit_curve(pts, smoothing=smoothing)  # type: ignore[arg-type]


def section_fit() -> list[Row]:
    rows = []
    for n in (50, 200, 1000):
        rng = np.random.default_rng(SEED + n)
        t = np.linspace(0.0, 1.2 * 2.0 * np.pi, n)
        pts = np.stack([0.03 * np.cos(t), 0.03 * np.sin(t), 0.004 * t], axis=1)
        pts = pts + rng.normal(scale=1e-4, size=pts.shape)
        for smoothing in ("alglib", "auto"):
            samples = timed(partial(_fit_once, pts, smoothing), N_FIT, warmup=3)
            med, p99 = _stats(samples)
            curve = fit_curve(pts, smoothing=smoothing)
            rows.append(
                Row(
                    "fit",
                    f"fit_curve {n} pts, {smoothing}",
                    med,
                    p99,
                    f"{5000.0 / med:.1f}× under the 5 ms target" if med <= 5000 else "OVER 5 ms",
                    f"m={curve.m}, rho={curve.rho:.2f}, kept {len(curve.points)}",
                )
            )
    return rows


CORE_TIMED_STEPS = 4000  # VF ticks timed per mode (20 s at 200 Hz)
CORE_SETTLE_S = 6.0  # untimed: pedal drawing (geometry) and the 2.5 s fade-in, then settle
PRESS_M = -0.010  # master depth target → 2 mm indentation of the slave tissue (contact)


def _core_plan(mode: str) -> Plan:
    """The hand's plan (master frame): the ``pvf demo`` task, or a line for pose mode.

    geometry: trace an S-shaped path for 3 s with the coag pedal held, release (a curve
    is fitted and fades in), then follow it there and back with lateral wander.
    pose: trace a straight path in contact, 2 mm off and 0.2 rad turned from the initial
    line, so the line is refitted on new points and tracked towards them all along.
    """
    scale = 0.2

    def plan(t: float) -> PlanPoint:
        if mode == "geometry":
            u = t / 3.0 if t < 3.0 else 0.5 + 0.5 * math.cos(2 * math.pi * (t - 3.0) / 8.0)
            y = -0.015 + 0.03 * u  # slave frame [m]
            x = 0.004 * math.sin(math.pi * y / 0.015)
            m, coag = Mode.GEOMETRY, t < 3.0
        else:
            w = 0.03 * (0.5 - 0.5 * math.cos(2 * math.pi * t / 6.0) - 0.5)  # along the path [m]
            x, y = 0.002 + math.sin(0.2) * w, math.cos(0.2) * w
            m, coag = Mode.POSE, False
        return PlanPoint(np.array([x / scale, y / scale, PRESS_M]), m, coag)

    return plan


def _core_closed_loop(mode: str) -> tuple[np.ndarray, float, float]:
    """Durations in [µs] of ``VFEngineCore.step`` in closed loop, the share of timed
    ticks at which the tank held the stiffness or the pose step, and the share at which
    the fixture was rendered (k > 0).

    The inputs are what the engine gets in operation: the synthetic plant of
    :mod:`services.vf_engine.synthetic` renders each command on a simulated 1 kHz master
    (port reports with the real force, spring energy and work, 5 master ticks per VF
    tick), a hand with wander and tremor, a tissue giving contact. Only the call to
    ``core.step`` itself is timed: the plant and building the inputs are not.
    """
    line = LineFixture(np.array([0.001, 0.0, 0.0]), np.eye(3), 0.1)
    core = VFEngineCore(EngineConfig(), initial_line=line if mode == "pose" else None)
    real_step = core.step
    samples: list[float] = []
    held: list[bool] = []
    engaged: list[bool] = []  # a stiff fixture, so the timed path is the full one
    n_settle = round(CORE_SETTLE_S / 0.005)
    clock = time.perf_counter_ns

    def timed_step(inp: EngineInputs) -> EngineOutput:
        t0 = clock()
        out = real_step(inp)
        dt_ns = clock() - t0
        if inp.t_s >= CORE_SETTLE_S - 1e-9:
            samples.append(dt_ns * 1e-3)
            held.append(out.state.stiffness_held or out.state.motion_scale < 1.0)
            engaged.append(out.state.k_n_per_m > 0.0)
        return out

    core.step = timed_step  # type: ignore[method-assign]
    duration_s = (n_settle + CORE_TIMED_STEPS) * 0.005
    hand = HandModel(wander_m=0.006, wander_hz=0.25)
    gc.disable()
    try:
        run_synthetic(core, _core_plan(mode), duration_s, SEED, TeleopMap(scale=0.2), hand)
    finally:
        gc.enable()
    n = CORE_TIMED_STEPS
    return np.array(samples[:n]), float(np.mean(held[:n])), float(np.mean(engaged[:n]))


def section_core_step() -> list[Row]:
    rows = []
    for mode in ("geometry", "pose"):
        samples, held, engaged = _core_closed_loop(mode)
        med, p99 = _stats(samples)
        note = (
            "curve fixture, warm nearest" if mode == "geometry" else "line, pose refit + tracking"
        )
        rows.append(
            Row(
                "core step",
                f"VFEngineCore.step, {mode} mode",
                med,
                p99,
                f"{30.0 / med:.2f}× the 30 µs target"
                if med <= 30.0
                else f"OVER 30 µs ({med / 30.0:.1f}×)",
                f"{note}, closed loop; k > 0 on {100 * engaged:.0f} %, tank held k or pose on "
                f"{100 * held:.0f} % of ticks; "
                f"{5000.0 / med:.0f}× inside the 5 ms VF period",
            )
        )
    return rows


SECTIONS: list[Callable[[], list[Row]]] = [section_nearest, section_fit, section_core_step]


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"{cpu}, {cores} cores usable, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.system()} {platform.release()}"
    )


def render(rows: Iterable[Row]) -> None:
    rows = list(rows)
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        for r in rows:
            print(f"{r.section} {r.name:48} {r.median_us:9.1f} {r.p99_us:9.1f} {r.ratio} {r.note}")
        return
    table = Table(title="VF core benchmarks (times in µs; target: nearest ≥ 10× ref, fit ≤ 5 ms)")
    for col in ("section", "case", "median", "p99", "speed-up", "note"):
        table.add_column(col, justify="right" if col in ("median", "p99") else "left")
    for r in rows:
        med = "" if math.isnan(r.median_us) else f"{r.median_us:.1f}"
        p99 = "" if math.isnan(r.p99_us) else f"{r.p99_us:.1f}"
        table.add_row(r.section, r.name, med, p99, r.ratio, r.note)
    Console(width=170).print(table)


def main() -> None:
    print("machine:", machine())
    print("OPENBLAS_NUM_THREADS =", os.environ.get("OPENBLAS_NUM_THREADS"))
    rows: list[Row] = []
    for section in SECTIONS:
        rows.extend(section())
    render(rows)


if __name__ == "__main__":
    main()
