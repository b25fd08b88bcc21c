"""The panels of the paper's Fig. 4 (pose adaptation) and Fig. 5 (geometry adaptation)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display needed
import matplotlib.pyplot as plt
import numpy as np

from hal.mujoco.plan_builder import TruePath
from hal.mujoco.scenario import Scenario
from pvf.experiments.log import RunLog

DELTA_N = 0.5


def _to_world(scenario: Scenario, p_base: np.ndarray) -> np.ndarray:
    T = scenario.psm.base.matrix()
    return p_base @ T[:3, :3].T + T[:3, 3]


def _common(axes: list[plt.Axes], log: RunLog, tank_limits: tuple[float, float]) -> None:
    """Stiffness, tank and master force panels (shared by both figures)."""
    vf, ms = log.vf, log.master
    ax = axes[0]
    ax.plot(vf.t_s, vf["k_n_per_m"], label="K_vf")
    ax.plot(vf.t_s, vf["k_desired_n_per_m"], "--", lw=0.8, label="K_vf,d")
    ax.set_ylabel("stiffness [N/m]")
    ax.legend(loc="upper right", fontsize=7)
    ax = axes[1]
    ax.plot(vf.t_s, vf["tank_energy_j"] * 1e3)
    for level, name in zip(tank_limits, ("ε", "T̄"), strict=True):
        ax.axhline(level * 1e3, color="grey", lw=0.7, ls=":")
        ax.text(vf.t_s[0], level * 1e3, f" {name}", fontsize=7, va="bottom")
    ax.set_ylabel("tank T [mJ]")
    ax = axes[2]
    ax.plot(ms.t_s, np.linalg.norm(ms["f_h_hat_n"], axis=1), lw=0.6, label="|f̂_h| (observer)")
    ax.plot(ms.t_s, np.linalg.norm(ms["f_vf_n"], axis=1), lw=0.8, label="|f_vf|")
    ax.set_ylabel("master force [N]")
    ax.legend(loc="upper right", fontsize=7)
    axes[2].set_xlabel("t [s]")


def pose_figure(
    log: RunLog, scenario: Scenario, paths: list[TruePath], tank: tuple[float, float], out: Path
) -> None:
    """Fig. 4: (a) VF and tool x, (b) stiffness, (c) tank, (d) slave force, (e) master force."""
    fig, axes = plt.subplots(5, 1, figsize=(7.0, 9.5), sharex=True)
    vf = log.vf
    origin_w = _to_world(scenario, vf["fixture_origin_m"])
    tip_w = _to_world(scenario, log.slave["tip_m"])
    ax = axes[0]
    ax.plot(log.slave.t_s, tip_w[:, 0] * 1e3, lw=0.7, label="tool x")
    ax.plot(vf.t_s, origin_w[:, 0] * 1e3, label="VF x")
    for p in paths:
        ax.hlines(p.points_world_m[0, 0] * 1e3, p.t_start_s, p.t_end_s, colors="k", lw=0.6, ls=":")
    ax.set_ylabel("x (world) [mm]")
    ax.legend(loc="upper right", fontsize=7)
    _common([axes[1], axes[2], axes[4]], log, tank)
    ax = axes[3]
    ax.plot(log.trocar.t_s, log.trocar["norm_n"], lw=0.7)
    ax.axhline(DELTA_N, color="r", lw=0.7, ls="--")
    ax.text(log.trocar.t_s[0], DELTA_N, " δ", color="r", fontsize=7, va="bottom")
    ax.set_ylabel("slave force [N]")
    for ax, letter in zip(axes, "abcde", strict=True):
        ax.set_title(f"({letter})", loc="left", fontsize=8)
    fig.suptitle("Pose adaptation (cf. Selvaggio et al. 2018, Fig. 4)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def geometry_figure(
    log: RunLog, scenario: Scenario, paths: list[TruePath], tank: tuple[float, float], out: Path
) -> None:
    """Fig. 5: (a), (b) fitted curves and points, (c) stiffness, (d) tank, (e) master force."""
    fig = plt.figure(figsize=(7.0, 9.5))
    grid = fig.add_gridspec(4, 2, height_ratios=[1.4, 1, 1, 1])
    curves = [f for f in log.fixtures if f.kind == "curve"]
    for k in range(2):
        ax = fig.add_subplot(grid[0, k])
        ax.set_title(f"({'ab'[k]}) fixture {k + 1}", loc="left", fontsize=8)
        if k < len(paths):
            pw = paths[k].points_world_m
            ax.plot(pw[:, 0] * 1e3, pw[:, 1] * 1e3, "k:", lw=0.8, label="planned")
        if k < len(curves):
            c = _to_world(scenario, np.array(curves[k].samples_m))
            pts = _to_world(scenario, np.array(curves[k].points_m).reshape(-1, 3))
            ax.plot(
                pts[:, 0] * 1e3,
                pts[:, 1] * 1e3,
                ".",
                ms=3,
                color="tab:pink" if k == 0 else "grey",
                label="points",
            )
            ax.plot(c[:, 0] * 1e3, c[:, 1] * 1e3, "r-", lw=1.5, label="fitted VF")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=6)
    axes = [fig.add_subplot(grid[i, :]) for i in (1, 2, 3)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    _common(axes, log, tank)
    for ax, letter in zip(axes, "cde", strict=True):
        ax.set_title(f"({letter})", loc="left", fontsize=8)
    fig.suptitle("Geometry adaptation (cf. Selvaggio et al. 2018, Fig. 5)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
