"""The numbers an experiment reports (summary.json), computed from its log alone."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from hal.mujoco.plan_builder import TruePath
from hal.mujoco.scenario import Scenario
from pvf.experiments.log import RunLog

ROUND_OFF_J = 1e-12  # summing ~1e5 products of ~1e-6 J: below this a margin is round-off


def margin_mj_text(margin_j: float) -> str:
    """A passivity margin given in [J], as text in [mJ]; round-off (within
    :data:`ROUND_OFF_J` of zero) shown as +0.0000, not as a "-0.0000" that reads as a
    violation."""
    return f"{0.0 if abs(margin_j) < ROUND_OFF_J else margin_j * 1e3:+.4f}"


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run (SI units in the names)."""

    tank_min_j: float
    tank_max_j: float
    tank_underflows: int | None  # None: no tank
    passivity_margin_min_j: float  # min over the run of S_0 − S_n − Σ f_vfᵀ Δx, T⁺
    energy_created_j: float  # max(0, −margin): what a non-passive law injected
    work_delivered_max_j: float  # max over n of Σ f_vfᵀ Δx (passive: ≤ S_0)
    storage_initial_j: float  # S_0 = V_0 + T_0
    stiffness_holds: int | None  # stiffness held (or lowered) by an empty tank; None: no tank
    stiffness_hold_s: tuple[float, ...]  # their durations
    k_max_n_per_m: float
    master_force_peak_switch_n: float  # |f̂_h| peak in the task-switching window
    fixture_force_peak_n: float
    lateral_error_rms_m: float  # slave tip vs the planned path, guided windows
    lateral_error_max_m: float
    lateral_error_rms_whole_m: float  # the same over the whole dissections (learning included)
    fixtures_fitted: int
    passivity_margin_min_at_s: float = math.nan  # when the margin was least [s]
    stiffness_hold_start_s: tuple[float, ...] = ()  # when each hold began [s]

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def _storage_and_work(log: RunLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (N,), storage S = V + max(T, 0) (N,), work Σ f_vfᵀ Δx since the start (N,)) in
    [J] at each VF tick.

    A tank below zero is no stored energy but a debt already delivered to the hand, so
    it counts as zero: with T itself, a law that overdraws (the paper's, or ours if its
    gate failed) would balance the books by construction, since every law here updates
    T from the same port report the work comes from.
    """
    ms, vf = log.master, log.vf
    idx = np.searchsorted(ms.t_s, vf.t_s)
    ok = (idx < len(ms.t_s)) & (np.abs(ms.t_s[np.minimum(idx, len(ms.t_s) - 1)] - vf.t_s) < 1e-6)
    idx, t = idx[ok], vf.t_s[ok]
    V, W = ms["spring_energy_j"][idx], ms["work_j"][idx]
    T = np.maximum(vf["tank_energy_j"][ok], 0.0)
    return t, V + T, W - W[0]


@dataclass(frozen=True)
class EnergyBooks:
    """The passivity figures of one run (SPEC §3.5), in [J].

    Attributes:
        margin_j: S_0 − S_n − Σ f_vfᵀ Δx at each VF tick (N,). For our tank the margin
            is the energy discarded at T̄ as long as T ≥ 0 (its update is exactly
            T_b = T_a + V_a − V_b − W): it shows a failure only through T < 0. The
            evidence that the gate works is the tank's minimum against ε and its
            underflow count; ``delivered_max_j`` is a bound that needs no tank at all.
        delivered_max_j: Largest work the fixture delivered to the hand since the start.
            Passivity with S ≥ 0 implies it never exceeds ``storage_initial_j``, whatever
            the tank's bookkeeping.
        storage_initial_j: S_0.
        t_s: The VF ticks of ``margin_j`` (N,) [s]. The margin is sampled at the
            engine's ticks (200 Hz) with the tank it committed, not at every 1 kHz tick
            of the master, whose state comes at 200 Hz.
    """

    margin_j: np.ndarray
    delivered_max_j: float
    storage_initial_j: float
    t_s: np.ndarray


def energy_books(log: RunLog) -> EnergyBooks:
    """The passivity margin and the work bound of ``log``."""
    t, S, W = _storage_and_work(log)
    if not len(W):
        return EnergyBooks(np.zeros(0), math.nan, math.nan, np.zeros(0))
    return EnergyBooks((S[0] - S) - W, float(max(W.max(), 0.0)), float(S[0]), t)


def lateral_error(
    log: RunLog, scenario: Scenario, paths: list[TruePath], whole: bool = False
) -> np.ndarray:
    """In-plane distance (M,) [m] of the slave tip from the planned path in its guided
    window (``whole``: over the whole dissection, from first contact)."""
    T = scenario.psm.base.matrix()
    tip_w = log.truth["psm_tip_m"] @ T[:3, :3].T + T[:3, 3]
    out = []
    for p in paths:
        t0 = p.t_start_s if whole else p.guided_from_s
        sel = (log.truth.t_s >= t0) & (log.truth.t_s <= p.t_end_s)
        if not np.any(sel):
            continue
        out.append(distance_to_polyline(tip_w[sel, :2], p.points_world_m[:, :2]))
    return np.concatenate(out) if out else np.zeros(0)


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance (M,) of each of ``points`` (M, 2) to the polyline through ``polyline``
    (N, 2), N ≥ 2: to the segments either side of the nearest vertex, exact for a polyline
    as dense as the planned paths (vertices 14 µm apart, the tool 0.1–1 mm off; measuring
    to every 4th vertex instead overstated the RMS by 1.3 %)."""
    _, i = cKDTree(polyline).query(points)  # (M,)
    best = np.full(len(points), np.inf)
    for j0 in (np.maximum(i - 1, 0), np.minimum(i, len(polyline) - 2)):
        a, b = polyline[j0], polyline[j0 + 1]  # (M, 2) each
        ab = b - a
        u = np.einsum("ij,ij->i", points - a, ab) / np.maximum(
            np.einsum("ij,ij->i", ab, ab), 1e-300
        )
        foot = a + np.clip(u, 0.0, 1.0)[:, None] * ab
        best = np.minimum(best, np.linalg.norm(points - foot, axis=1))
    return best


def hold_spans(
    log: RunLog, merge_gap_s: float = 0.05, min_s: float = 0.02
) -> list[tuple[float, float]]:
    """(start, duration) [s] of the stretches where the tank held (or lowered) the
    stiffness: when a hold happened tells what caused it, which a length alone did not
    (review finding: the geometry run's hold had been read as the second fade-in's).

    The engine flags a tick when the tank allowed less stiffness than the tracking law
    asked for; flagged stretches closer than ``merge_gap_s`` are one hold.
    """
    vf = log.vf
    held = vf["stiffness_held"] > 0.5
    # Each flagged tick stands for its whole VF period: a stretch of n ticks lasts n
    # periods (the span from its first to its last tick is one period short).
    period = float(np.median(np.diff(vf.t_s))) if len(vf.t_s) > 1 else 0.0
    runs: list[list[float]] = []
    for t, h in zip(vf.t_s, held, strict=True):
        if not h:
            continue
        if runs and t - runs[-1][1] <= merge_gap_s:
            runs[-1][1] = t
        else:
            runs.append([t, t])
    spans = [(a, b - a + period) for a, b in runs]
    return [(a, d) for a, d in spans if d >= min_s - 1e-9]


def run_metrics(
    log: RunLog,
    scenario: Scenario,
    paths: list[TruePath],
    switch_window_s: tuple[float, float],
) -> RunMetrics:
    """Every metric of one run."""
    books = energy_books(log)
    margin = books.margin_j
    err = lateral_error(log, scenario, paths)
    err_whole = lateral_error(log, scenario, paths, whole=True)
    ms = log.master
    win = (ms.t_s >= switch_window_s[0]) & (ms.t_s <= switch_window_s[1])
    fh = np.linalg.norm(ms["f_h_hat_n"], axis=1)
    holds = hold_spans(log)
    tank = log.vf["tank_energy_j"]
    m_min = float(margin.min()) if len(margin) else math.nan
    return RunMetrics(
        tank_min_j=float(tank.min()),
        tank_max_j=float(tank.max()),
        tank_underflows=int(log.vf["tank_underflows"].max()),
        passivity_margin_min_j=m_min,
        energy_created_j=0.0 if m_min >= -ROUND_OFF_J else -m_min,
        work_delivered_max_j=books.delivered_max_j,
        storage_initial_j=books.storage_initial_j,
        passivity_margin_min_at_s=float(books.t_s[np.argmin(margin)]) if len(margin) else math.nan,
        stiffness_holds=len(holds),
        stiffness_hold_s=tuple(round(d, 3) for _, d in holds),
        stiffness_hold_start_s=tuple(round(a, 3) for a, _ in holds),
        k_max_n_per_m=float(log.vf["k_n_per_m"].max()),
        master_force_peak_switch_n=float(fh[win].max()) if np.any(win) else math.nan,
        fixture_force_peak_n=float(np.linalg.norm(ms["f_vf_n"], axis=1).max()),
        lateral_error_rms_m=_rms(err),
        lateral_error_max_m=float(err.max()) if len(err) else math.nan,
        lateral_error_rms_whole_m=_rms(err_whole),
        fixtures_fitted=len({f.version for f in log.fixtures if f.kind == "curve"}),
    )


def _rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err**2))) if len(err) else math.nan
