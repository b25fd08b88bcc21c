"""``pvf demo``: the VF engine core on a synthetic geometry-adaptation task.

A scripted hand traces a curved dissection path on a flat synthetic tissue with the coag
pedal held, releases it (a curve is fitted and fades in), then follows the path again
with slow lateral wander; the same hand and seed run once more with the fixture off.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import typer

from services.vf_engine.config import EngineConfig
from services.vf_engine.core import VFEngineCore
from services.vf_engine.io_types import Mode
from services.vf_engine.synthetic import HandModel, PlanPoint, run_synthetic

SCALE = 0.2
PRESS_M = -0.010  # master depth target → 2 mm indentation on the slave


def planned_path_slave(u: np.ndarray) -> np.ndarray:
    """The true dissection path (N, 3) on the tissue surface, slave frame, u ∈ [0, 1]."""
    y = -0.015 + 0.03 * u
    return np.column_stack([0.004 * np.sin(np.pi * y / 0.015), y, np.zeros_like(u)])


def make_plan(duration_s: float, mode: Mode) -> tuple[Callable[[float], PlanPoint], float]:
    record_s = 0.3 * duration_s
    guided_s = duration_s - record_s

    def plan(t: float) -> PlanPoint:
        if t < record_s:
            u, coag = t / record_s, mode is Mode.GEOMETRY
        else:
            tau = (t - record_s) / guided_s
            u, coag = 0.5 * (1 - np.cos(2 * np.pi * tau)), False  # there and back
        p = planned_path_slave(np.array([u]))[0] / SCALE
        return PlanPoint(np.array([p[0], p[1], PRESS_M]), mode, coag)

    return plan, record_s


def lateral_error_m(tips: np.ndarray) -> np.ndarray:
    """In-plane distance (N,) of slave tips from the true path, in [m]."""
    ref = planned_path_slave(np.linspace(0, 1, 4001))[:, :2]
    d = np.linalg.norm(tips[:, None, :2] - ref[None, :, :], axis=2)
    return d.min(axis=1)


def run_demo(seed: int, duration_s: float) -> None:
    """Run with and without the fixture and print what happened."""
    hand = HandModel(wander_m=0.006, wander_hz=0.25)
    results = {}
    for mode in (Mode.GEOMETRY, Mode.OFF):
        core = VFEngineCore(EngineConfig())
        plan, record_s = make_plan(duration_s, mode)
        t0 = time.perf_counter()
        log, ledger = run_synthetic(core, plan, duration_s, seed, hand=hand)
        wall = time.perf_counter() - t0
        t = np.array(log.t_s)
        guided = t > record_s + 3.0  # after the fade-in
        err = lateral_error_m(np.array(log.slave_tip_m)[guided])
        results[mode] = (core, log, ledger, err, wall)
    core, log, ledger, err_on, wall = results[Mode.GEOMETRY]
    err_off = results[Mode.OFF][3]
    fx = core.fixture
    typer.echo(f"synthetic geometry-adaptation demo, {duration_s:.0f} s, seed {seed}")
    typer.echo(f"  interaction points recorded : {len(core.drawing_points())}")
    if fx is not None:
        length = float(getattr(fx.geometry, "length", float("nan")))
        typer.echo(f"  fitted curve length         : {length * 1e3:.1f} mm (slave)")
    typer.echo(f"  stiffness max               : {max(log.k_n_per_m):.0f} N/m")
    lo, hi = min(log.tank_j) * 1e3, max(log.tank_j) * 1e3
    typer.echo(f"  tank min / max              : {lo:.2f} / {hi:.2f} mJ")
    typer.echo(f"  passivity margin (min)      : {ledger.margin_min_j * 1e3:+.4f} mJ (must be ≥ 0)")
    typer.echo(f"  ticks with stiffness held   : {sum(log.held)}")
    typer.echo(
        f"  lateral error RMS / max     : {_rms(err_on) * 1e3:.2f} / {err_on.max() * 1e3:.2f} mm "
        f"with fixture, {_rms(err_off) * 1e3:.2f} / {err_off.max() * 1e3:.2f} mm without"
    )
    typer.echo(f"  wall time                   : {wall:.2f} s ({duration_s / wall:.1f}× real time)")


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))
