"""Simulator speed: real-time factor of the world against bare `mj_step` on the same model,
and real-time-mode period jitter at 1 kHz (SPEC §6: bare simulation ≥ 20× real time).

    python bench/sim.py [--ticks 20000] [--realtime-s 3]

Rows (per tick of dt = 1 ms): `mj_step` alone on the world's model (the reference);
`SimWorld.step` (both arms enabled, holding through their PIDs); `SimRunner.tick` (world +
scripted surgeon + trocar sensor); the same with the tool pressing on the phantom, with the
per-tick ground-truth log, and with a device-level controller (MTM servo_jf gravity
compensation, PSM servo_jp every tick).
Real time: `SimRunner.run_realtime` with the hybrid sleep+spin wait (two spin margins), and
sleep only. Jitter figures depend on the machine's load: run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np

from hal.mujoco import GravityCompensation, RealTimeClock, SimRunner, load_scenario


def _per_tick_s(step: Callable[[], None], ticks: int) -> float:
    for _ in range(min(ticks // 10, 1000)):  # warm up (caches, warm starts)
        step()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(ticks):
            step()
        best = min(best, (time.perf_counter() - t0) / ticks)
    return float(best)


def _pressing_runner(scenario_name: str) -> tuple[SimRunner, Callable[[], None]]:
    runner = SimRunner(load_scenario(scenario_name))
    runner.connect()
    q = np.array(runner.scenario.psm.q0)
    q[2] += 0.018 + 1.0 / 300.0  # ~1 N into the phantom
    runner.psm.servo_jp(q)
    runner.run_lockstep(1500)
    if np.linalg.norm(runner.world.contact_force_n) <= 0.5:
        raise RuntimeError("the tool should be pressing the phantom for the contact case")
    return runner, runner.tick


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000, help="ticks per timed run")
    parser.add_argument("--realtime-s", type=float, default=3.0, help="real-time run length")
    parser.add_argument("--scenario", default="default")
    args = parser.parse_args()

    scenario = load_scenario(args.scenario)
    dt = scenario.dt_s
    runner = SimRunner(scenario)
    runner.connect()
    world = runner.world
    ref_data = mujoco.MjData(world.model)
    ref_data.qpos[:] = world.data.qpos
    m = world.model

    rows: list[tuple[str, float]] = [
        ("mj_step (reference)", _per_tick_s(lambda: mujoco.mj_step(m, ref_data), args.ticks)),
        ("SimWorld.step", _per_tick_s(world.step, args.ticks)),
    ]
    runner.reset()
    rows.append(("SimRunner.tick (+surgeon, sensor)", _per_tick_s(runner.tick, args.ticks)))
    _, tick = _pressing_runner(args.scenario)
    rows.append(("SimRunner.tick, tool in contact", _per_tick_s(tick, args.ticks)))
    logged = SimRunner(scenario, record_ticks=5 * args.ticks)
    logged.connect()
    rows.append(("SimRunner.tick + TruthLog", _per_tick_s(logged.tick, args.ticks)))

    controlled = SimRunner(scenario)
    controlled.connect()
    gravity = GravityCompensation(controlled.world, controlled.mtm.name)
    q_psm = np.array(scenario.psm.q0)

    def controller(r: SimRunner) -> None:
        r.mtm.servo_jf(gravity.torque(r.mtm.measured_js().position))
        r.psm.servo_jp(q_psm)

    rows.append(
        (
            "SimRunner.tick + device controller",
            _per_tick_s(lambda: controlled.tick(controller), args.ticks),
        )
    )

    reference = rows[0][1]
    print(
        f"scenario {scenario.name!r}, dt = {dt * 1e3:g} ms, {args.ticks} ticks per run (best of 3)"
    )
    print(f"{'loop':38s} {'µs/tick':>9s} {'× real time':>12s} {'/ mj_step':>10s}")
    for name, per_tick in rows:
        print(
            f"{name:38s} {per_tick * 1e6:9.1f} {dt / per_tick:12.1f} {per_tick / reference:10.2f}"
        )
    bare = rows[1][1]
    verdict = "meets" if dt / bare >= 20.0 else "MISSES"
    print(f"bare world: {dt / bare:.1f}× real time — {verdict} the ≥ 20× target (SPEC §6)")

    n_rt = round(args.realtime_s / dt)
    print(f"\nreal time, {n_rt} periods of {dt * 1e3:g} ms (SimRunner.run_realtime):")
    print(
        f"{'wait':22s} {'p50 µs':>8s} {'p99 µs':>8s} {'max µs':>8s} {'misses':>7s} {'miss %':>7s}"
    )
    waits = (("sleep + spin 200 µs", 2e-4), ("sleep + spin 500 µs", 5e-4), ("sleep only", 0.0))
    for label, spin_s in waits:
        rt = SimRunner(scenario)
        rt.connect()
        stats = rt.run_realtime(n_rt, clock=RealTimeClock(dt, spin_s=spin_s))
        print(
            f"{label:22s} {stats.jitter_p50_s * 1e6:8.1f} {stats.jitter_p99_s * 1e6:8.1f} "
            f"{stats.jitter_max_s * 1e6:8.1f} {stats.deadline_misses:7d} "
            f"{100 * stats.miss_ratio:7.3f}"
        )
    print("(jitter = wake-up lateness after each deadline; SPEC §6: p99 < 200 µs, misses < 0.1 %)")


if __name__ == "__main__":
    main()
