"""``pvf experiment ...`` and ``pvf plot``: the paper's experiments on the simulated system."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from pvf.cli.errors import CLIError, run_guarded

if TYPE_CHECKING:
    from pvf.experiments.spec import Variant

experiment_app = typer.Typer(
    help="Reproduce the paper's experiments (SPEC §5) with baselines.",
    no_args_is_help=True,
    rich_markup_mode=None,  # as pvf's: "[s]" is a unit, not markup
)

OUT = typer.Option(Path("runs"), "--out", help="output folder (one subfolder per experiment)")
DURATION = typer.Option(
    None, "--duration", min=1.0, max=600.0, help="[s]; default: the scenario's (60 or 70 s)"
)
JOBS = typer.Option(2, "--jobs", min=1, max=8, help="variants run at once (each a whole system)")
VARIANTS = typer.Option(
    "ours,paper,no_tank,no_fixture", "--variants", help="comma-separated subset"
)
SEED = typer.Option(
    None, "--seed", min=0, help="the surgeon's and sensor's randomness; default: the scenario's (1)"
)

DRAWING_WANDER = typer.Option(
    None,
    "--drawing-wander",
    min=0.0,
    max=5.0,
    help="the surgeon's wander while drawing a fixture, relative to its dissecting one "
    "(default: the scenario's; geometry: 0.25, a careful drawing; 1.0: as it dissects)",
)


def _variants(variants: str) -> list[Variant]:
    from pvf.experiments.spec import Variant

    try:
        chosen = [Variant(v.strip()) for v in variants.split(",") if v.strip()]
    except ValueError:
        chosen = []
    if not chosen:
        valid = ", ".join(v.value for v in Variant)
        raise CLIError(f"--variants {variants!r}: valid variants are {valid}")
    return chosen


def _run(
    name: str,
    out: Path,
    duration: float | None,
    jobs: int,
    variants: str,
    seed: int | None,
    drawing_wander: float | None = None,
) -> dict[str, object]:
    from pvf.experiments.report import run_experiment
    from pvf.experiments.spec import EXPERIMENTS, Variant

    chosen = _variants(variants)
    folder = out / name
    typer.echo(f"{name}: {len(chosen)} runs of the whole system (lockstep, over Zenoh) → {folder}")
    spec = EXPERIMENTS[name].with_seed(seed).with_drawing_wander(drawing_wander)
    summary = run_experiment(spec, folder, duration, chosen, jobs)
    _print_summary(summary, folder, with_ours=Variant.OURS in chosen)
    return summary


def _print_summary(summary: dict[str, object], folder: Path, with_ours: bool = True) -> None:
    from pvf.experiments.compare import compare_table

    typer.echo(compare_table([summary]))
    if with_ours:
        typer.echo(
            f"wrote {folder / 'summary.json'}, {folder / 'figure.png'}, {folder / 'run.mcap'}"
        )
        return
    # The figure and run.mcap are ours'; the variants' logs are under logs/.
    typer.echo(f"wrote {folder / 'summary.json'} and the runs' logs in {folder / 'logs'}")
    stale = [p.name for p in (folder / "figure.png", folder / "run.mcap") if p.exists()]
    if stale:
        typer.echo(
            f"note: {' and '.join(stale)} in {folder} are from an earlier run: this one had "
            "no 'ours' variant"
        )


@experiment_app.command("pose-adaptation")
def pose_adaptation(
    out: Path = OUT,
    duration: float = DURATION,
    jobs: int = JOBS,
    variants: str = VARIANTS,
    seed: int = SEED,
) -> None:
    """Fig. 4: straight dissections in two regions; the line's pose is refitted."""
    run_guarded(lambda: _run("pose-adaptation", out, duration, jobs, variants, seed))


@experiment_app.command("geometry-adaptation")
def geometry_adaptation(
    out: Path = OUT,
    duration: float = DURATION,
    jobs: int = JOBS,
    variants: str = VARIANTS,
    seed: int = SEED,
    drawing_wander: float = DRAWING_WANDER,
) -> None:
    """Fig. 5: hold-to-redraw a curve, guidance, redraw after the phantom moves."""
    run_guarded(
        lambda: _run("geometry-adaptation", out, duration, jobs, variants, seed, drawing_wander)
    )


@experiment_app.command("all")
def all_experiments(
    out: Path = OUT,
    duration: float = DURATION,
    jobs: int = JOBS,
    variants: str = VARIANTS,
    seed: int = SEED,
    drawing_wander: float = DRAWING_WANDER,
) -> None:
    """Both experiments, then the comparison table."""

    def body() -> None:
        for name in ("pose-adaptation", "geometry-adaptation"):
            _run(name, out, duration, jobs, variants, seed, drawing_wander)
        _compare(out)

    run_guarded(body)


@experiment_app.command("seeds")
def seeds(
    name: str = typer.Argument(..., help="pose-adaptation or geometry-adaptation"),
    seed_list: str = typer.Option("1-5", "--seeds", help="e.g. 1-5 or 1,4,9"),
    out: Path = typer.Option(Path("runs"), "--out", help="output folder (<out>/<name>-seeds)"),
    duration: float = DURATION,
    jobs: int = JOBS,
    variants: str = typer.Option("ours,no_fixture", "--variants", help="comma-separated"),
    drawing_wander: float = DRAWING_WANDER,
) -> None:
    """One experiment over several seeds: the path-error cut per seed, its mean and spread."""
    run_guarded(lambda: _seeds(name, seed_list, out, duration, jobs, variants, drawing_wander))


def _seeds(
    name: str,
    seed_list: str,
    out: Path,
    duration: float | None,
    jobs: int,
    variants: str,
    drawing_wander: float | None = None,
) -> None:
    from pvf.experiments.seeds import SeedListError, parse_seeds, run_seeds, seeds_table
    from pvf.experiments.spec import EXPERIMENTS

    if name not in EXPERIMENTS:
        raise CLIError(f"no experiment {name!r}; valid: {', '.join(EXPERIMENTS)}")
    try:
        chosen_seeds = parse_seeds(seed_list)
    except SeedListError as e:
        raise CLIError(f"--seeds: {e}") from None
    chosen = _variants(variants)
    folder = out / f"{name}-seeds"
    typer.echo(
        f"{name}: seeds {', '.join(map(str, chosen_seeds))}, variants "
        f"{', '.join(v.value for v in chosen)} → {folder}"
    )
    spec = EXPERIMENTS[name].with_drawing_wander(drawing_wander)
    sweep = run_seeds(spec, chosen_seeds, folder, duration, chosen, jobs)
    typer.echo(seeds_table(sweep))
    typer.echo(f"wrote {folder / 'seeds.md'}, {folder / 'seeds.json'}")


@experiment_app.command("compare")
def compare(out: Path = OUT) -> None:
    """Print (and write as compare.md) the table of every experiment found under --out."""
    run_guarded(lambda: _compare(out))


def _compare(out: Path) -> None:
    from pvf.experiments.compare import compare_table

    found = sorted(out.glob("*/summary.json"))
    if not found:
        raise CLIError(f"no summary.json under {out}; run `pvf experiment all --out {out}` first")
    table = compare_table([_summary(p) for p in found])
    (out / "compare.md").write_text(table + "\n")
    typer.echo(table)
    typer.echo(f"wrote {out / 'compare.md'}")


SUMMARY_KEYS = ("experiment", "duration_s", "seed", "runs")


def _summary(path: Path) -> dict[str, object]:
    """A summary.json written by `pvf experiment`, or a CLIError naming the file."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CLIError(f"{path}: not a readable summary ({e})") from None
    except RecursionError:
        raise CLIError(f"{path}: not a readable summary (nested too deeply)") from None
    missing = [k for k in SUMMARY_KEYS if not isinstance(summary, dict) or k not in summary]
    runs = summary.get("runs") if isinstance(summary, dict) else None
    if (
        missing
        or not isinstance(runs, dict)
        or not all(
            isinstance(r, dict) and {"metrics", "real_time_factor"} <= r.keys()
            for r in runs.values()
        )
    ):
        what = f"no {', '.join(missing)}" if missing else "runs without metrics"
        raise CLIError(f"{path}: not a summary of `pvf experiment` ({what})")
    return summary


def register(app: typer.Typer) -> None:
    """Add ``experiment`` and ``plot`` to ``app``."""
    app.add_typer(experiment_app, name="experiment")

    @app.command()
    def plot(
        log: Path = typer.Argument(..., help="a run.mcap written by `pvf experiment`"),
        out: Path = typer.Option(
            None, "--out", help="figure file [default: figure.png beside the log]"
        ),
    ) -> None:
        """Redraw an experiment's figure from its log."""
        run_guarded(lambda: _plot(log, out))


def _plot(log: Path, out: Path | None) -> None:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from pvf.experiments.figures import geometry_figure, pose_figure
    from pvf.experiments.log import read_run
    from pvf.experiments.spec import EXPERIMENTS
    from services.vf_engine.config import EngineConfig
    from services.vf_engine.io_types import Mode

    if not log.is_file():
        raise CLIError(f"no such log: {log}")
    try:
        with log.open("rb") as f:
            records = make_reader(f).iter_metadata()
            meta = {k: v for rec in records for k, v in rec.metadata.items()}
    except (McapError, struct.error) as exc:  # (struct: a file of a few bytes, review)
        why = "too short" if isinstance(exc, struct.error) else type(exc).__name__
        raise CLIError(
            f"{log} is not a readable MCAP file ({why}: truncated, or another "
            "format); `mcap recover` may rescue a log cut off by a crash"
        ) from None
    name = meta.get("experiment")
    if name not in EXPERIMENTS:
        raise CLIError(
            f"{log} does not say which experiment it is (metadata 'experiment' = {name!r})"
        )
    spec = EXPERIMENTS[name]
    scenario = spec.load()
    run = read_run(log)
    empty = [name for name in ("master", "vf", "trocar", "slave") if not len(getattr(run, name))]
    if empty:
        raise CLIError(f"{log} holds no {', '.join(empty)} states: nothing to draw")
    cfg = EngineConfig()
    target = out or log.with_name("figure.png")
    draw = pose_figure if spec.mode is Mode.POSE else geometry_figure
    draw(run, scenario, spec.paths(scenario), (cfg.tank_lower_j, cfg.tank_upper_j), target)
    typer.echo(f"wrote {target}")
