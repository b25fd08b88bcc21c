"""The side-by-side table: our tank, the paper's law and no tank, with and without fixture."""

from __future__ import annotations

import math

from pvf.experiments.metrics import margin_mj_text

MARGIN = "margin"  # format of the passivity margin: round-off shown as +0.0000
ROWS = (
    ("passivity margin min [mJ]", "passivity_margin_min_j", 1, MARGIN),
    ("energy created [mJ]", "energy_created_j", 1e3, "{:.3f}"),
    ("work delivered max / S_0 [mJ]", ("work_delivered_max_j", "storage_initial_j"), 1e3, "{:.2f}"),
    ("tank min / max [mJ]", ("tank_min_j", "tank_max_j"), 1e3, "{:.2f}"),
    ("tank underflows (T < ε)", "tank_underflows", 1, "{:d}"),
    ("stiffness holds (empty tank)", "stiffness_holds", 1, "{:d}"),
    ("K max [N/m]", "k_max_n_per_m", 1, "{:.0f}"),
    ("master force peak at switch [N]", "master_force_peak_switch_n", 1, "{:.2f}"),
    ("path error RMS [mm]", "lateral_error_rms_m", 1e3, "{:.3f}"),
    ("path error max [mm]", "lateral_error_max_m", 1e3, "{:.3f}"),
    ("path error RMS, whole dissection [mm]", "lateral_error_rms_whole_m", 1e3, "{:.3f}"),
)
COLUMNS = ("ours", "paper", "no_tank", "no_fixture")


def _cell(metrics: dict[str, object], key: object, scale: float, fmt: str) -> str:
    if isinstance(key, tuple):
        return " / ".join(_cell(metrics, k, scale, fmt) for k in key)
    v = metrics.get(str(key))
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if fmt == MARGIN:
        return margin_mj_text(float(v))  # type: ignore[arg-type]
    if fmt == "{:d}":
        return fmt.format(int(v))  # type: ignore[call-overload]
    return fmt.format(float(v) * scale)  # type: ignore[arg-type]


def compare_table(summaries: list[dict[str, object]]) -> str:
    """A markdown table per experiment, variants as columns."""
    out = []
    for s in summaries:
        runs: dict[str, dict[str, object]] = s["runs"]  # type: ignore[assignment]
        cols = [c for c in COLUMNS if c in runs]
        gains = s.get("drawing_wander_gains")
        drawing = (
            f", drawing wander ×{', '.join(f'{g:g}' for g in gains)}"
            if isinstance(gains, list) and gains
            else ""
        )
        out.append(
            f"### {s['experiment']} ({s['duration_s']:.0f} s simulated, seed {s['seed']}"
            f"{drawing})\n"
        )
        out.append("| metric | " + " | ".join(cols) + " |")
        out.append("|---" * (len(cols) + 1) + "|")
        for label, key, scale, fmt in ROWS:
            cells = [_cell(runs[c]["metrics"], key, scale, fmt) for c in cols]  # type: ignore[arg-type]
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        rtf = [f"{runs[c]['real_time_factor']:.2f}×" for c in cols]
        out.append("| real-time factor | " + " | ".join(rtf) + " |")
        red = s.get("path_error_rms_reduction")
        if isinstance(red, float):
            whole = s.get("path_error_rms_reduction_whole")
            tail = (
                f" ({whole * 100:.0f} % over the whole dissections)"
                if isinstance(whole, float)
                else ""
            )
            out.append(f"\nThe fixture cuts the RMS path error by {red * 100:.0f} %{tail}.\n")
    return "\n".join(out)
