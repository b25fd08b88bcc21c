"""``pvf``: run services, drive the pedals and modes, run demos and experiments.

Every command prints one clear error line and exits non-zero on failure; tracebacks are
for ``--debug``.
"""

from __future__ import annotations

import sys
from importlib.metadata import version as _metadata_version

import typer

from pvf import __version__
from pvf.cli.errors import run_guarded

app = typer.Typer(
    name="pvf",
    help="passive-vf: passively adapted guidance virtual fixtures for the dVRK.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # Plain help text: rich markup would swallow the units, e.g. "[s]".
    rich_markup_mode=None,
)


@app.command()
def version() -> None:
    """Print the passive-vf version and those of its key dependencies."""
    import mujoco
    import numpy
    import pinocchio

    typer.echo(f"passive-vf {__version__}")
    typer.echo(
        f"python {sys.version.split()[0]}, numpy {numpy.__version__}, "
        f"pinocchio {pinocchio.__version__}, mujoco {mujoco.__version__}, "
        f"zenoh {_metadata_version('eclipse-zenoh')}"
    )


@app.command()
def demo(
    seed: int = typer.Option(7, help="random seed of the synthetic surgeon"),
    # At least 6 s: the guided part (70 %) must outlast the 2.5 s fade-in it is scored after.
    duration_s: float = typer.Option(20.0, "--duration", min=6.0, max=600.0, help="[s]"),
) -> None:
    """Run the VF engine core on a synthetic geometry-adaptation task and report it."""
    from pvf.cli.demo import run_demo

    run_guarded(lambda: run_demo(seed=seed, duration_s=duration_s))


from pvf.cli import experiment as _experiment  # noqa: E402
from pvf.cli import operator as _operator  # noqa: E402
from pvf.cli import services as _services  # noqa: E402
from pvf.cli import sim as _sim  # noqa: E402
from pvf.cli import up as _up  # noqa: E402

_services.register(app)
_sim.register(app)
_up.register(app)
_operator.register(app)
_experiment.register(app)


def main() -> None:
    """Console entry point."""
    app()


if __name__ == "__main__":
    main()
