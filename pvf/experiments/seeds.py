"""One experiment over several seeds: how much of the result is the method, how much luck.

The seed draws the scripted surgeon's tremor and wander and the sensor's noise
(:class:`hal.mujoco.scenario.Scenario`), so a sweep is the same surgeon doing the same task
with other hands. Each seed is a whole :func:`pvf.experiments.report.run_experiment` in
``<out>/seed-<n>/``; the sweep writes ``seeds.json`` and ``seeds.md`` beside them.
"""

from __future__ import annotations

import math
import re
import statistics
from collections.abc import Sequence
from pathlib import Path

from pvf.experiments.metrics import ROUND_OFF_J, margin_mj_text
from pvf.experiments.report import json_text, run_experiment
from pvf.experiments.spec import ExperimentSpec, Variant

SWEEP_VARIANTS = (Variant.OURS, Variant.NO_FIXTURE)
TARGET_CUT = 0.5  # SPEC §5 / issue: the fixture halves the RMS path error
_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")
MAX_SEEDS = 100


class SeedListError(ValueError):
    """A seed list that is not of the form ``1,2,5-8`` (non-negative, at most 100 seeds)."""


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1-3,7"`` → ``(1, 2, 3, 7)``: comma-separated seeds or inclusive ranges, in the
    order given, duplicates dropped.

    Raises:
        SeedListError: On anything else, naming the bad item and the valid form.
    """
    seeds: list[int] = []
    for item in (part.strip() for part in text.split(",")):
        m = _RANGE.match(item)
        if m is None:
            raise SeedListError(
                f"seed list {text!r}: {item!r} is not a seed or a range; valid: "
                "non-negative integers and ranges like 1-5, comma-separated"
            )
        lo, hi = int(m[1]), int(m[2] or m[1])
        if hi < lo:
            raise SeedListError(f"seed list {text!r}: range {item!r} runs backwards")
        seeds.extend(s for s in range(lo, min(hi, lo + MAX_SEEDS) + 1) if s not in seeds)
        if len(seeds) > MAX_SEEDS:
            raise SeedListError(f"seed list {text!r}: more than {MAX_SEEDS} seeds")
    return tuple(seeds)


def run_seeds(
    spec: ExperimentSpec,
    seeds: Sequence[int],
    out: Path,
    duration_s: float | None = None,
    variants: Sequence[Variant] = SWEEP_VARIANTS,
    jobs: int = 2,
) -> dict[str, object]:
    """Run ``spec`` once per seed into ``out/seed-<n>/``; write and return the sweep."""
    summaries = [
        run_experiment(spec.with_seed(s), out / f"seed-{s}", duration_s, variants, jobs)
        for s in seeds
    ]
    sweep = sweep_summary(spec.name, summaries)
    out.mkdir(parents=True, exist_ok=True)
    (out / "seeds.json").write_text(json_text(sweep))
    (out / "seeds.md").write_text(seeds_table(sweep) + "\n")
    return sweep


def sweep_summary(name: str, summaries: Sequence[dict[str, object]]) -> dict[str, object]:
    """Per seed: path error RMS of ours and of no fixture [m], the cut, the cut over the
    whole dissections, every variant's passivity margin [J] and our tank's minimum [J];
    then the cut's spread."""
    rows = []
    for s in summaries:
        runs: dict[str, dict[str, dict[str, float]]] = s["runs"]  # type: ignore[assignment]
        row: dict[str, object] = {"seed": s["seed"]}
        for v in ("ours", "no_fixture"):
            if v in runs:
                row[f"path_error_rms_{v}_m"] = runs[v]["metrics"]["lateral_error_rms_m"]
        row["cut"] = s.get("path_error_rms_reduction")
        row["cut_whole"] = s.get("path_error_rms_reduction_whole")
        row["margin_min_j"] = {v: r["metrics"]["passivity_margin_min_j"] for v, r in runs.items()}
        if "ours" in runs:  # the evidence the gate works: the margin alone is an identity
            row["tank_min_ours_j"] = runs["ours"]["metrics"].get("tank_min_j")
        rows.append(row)
    cuts = [float(r["cut"]) for r in rows if isinstance(r["cut"], float)]
    stats: dict[str, object] = {}
    if cuts:
        stats = {
            "cut_mean": statistics.fmean(cuts),
            "cut_sd": statistics.stdev(cuts) if len(cuts) > 1 else math.nan,
            "cut_min": min(cuts),
            "cut_max": max(cuts),
            "seeds_meeting_target": sum(c >= TARGET_CUT for c in cuts),
        }
    return {"experiment": name, "target_cut": TARGET_CUT, "seeds": rows, **stats}


def seeds_table(sweep: dict[str, object]) -> str:
    """The sweep as markdown: a row per seed, then the cut's mean, spread and range."""
    rows: list[dict[str, object]] = sweep["seeds"]  # type: ignore[assignment]
    present = {v for r in rows for v in r["margin_min_j"]}  # type: ignore[attr-defined]
    variants = [v.value for v in Variant if v.value in present]

    def mm(r: dict[str, object], key: str) -> str:
        v = r.get(key)
        return f"{float(v) * 1e3:.3f}" if isinstance(v, float) else "–"  # [m] → [mm]

    def pct(v: object) -> str:
        return f"{-100 * float(v):+.1f} %" if isinstance(v, float) else "–"

    head = ["seed", "path error RMS ours [mm]", "no fixture [mm]", "change", "whole dissections"]
    head += [f"margin min {v} [mJ]" for v in variants]
    head.append("tank min ours [mJ]")
    out = [f"### {sweep['experiment']}: {len(rows)} seeds\n"]
    out += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in rows:
        margins: dict[str, float] = r["margin_min_j"]  # type: ignore[assignment]
        cells = [str(r["seed"]), mm(r, "path_error_rms_ours_m")]
        cells += [mm(r, "path_error_rms_no_fixture_m"), pct(r["cut"]), pct(r["cut_whole"])]
        cells += [margin_mj_text(margins[v]) if v in margins else "–" for v in variants]
        cells.append(mm(r, "tank_min_ours_j"))  # [J] → [mJ], as mm() scales [m] → [mm]
        out.append("| " + " | ".join(cells) + " |")
    if "cut_mean" in sweep:
        sd = float(sweep["cut_sd"])  # type: ignore[arg-type]
        spread = "" if math.isnan(sd) else f" ± {100 * sd:.1f} (sd)"
        out.append(
            f"\nThe fixture changes the RMS path error by {pct(sweep['cut_mean'])}{spread}, "
            f"from {pct(sweep['cut_min'])} to {pct(sweep['cut_max'])}; "
            f"{sweep['seeds_meeting_target']} of {len(rows)} seeds meet the "
            f"{pct(sweep['target_cut'])} target. Margins within {ROUND_OFF_J:g} J of zero "
            "are round-off, shown as 0; our tank's minimum is to be read against ε."
        )
    return "\n".join(out)
