"""`tendril experiment ...`: the paper's experiments."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..errors import InputError
from ..files import load_feature_table, load_scenario, write_json


def progress_bar(console: Console) -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=console, transient=False)


def planar(
    out: Path = typer.Option(..., "--out", help="folder for table.json and theta.json"),
    features: Path = typer.Option(None, "--features", help="feature-table JSON to learn on (offline)"),
    seed: int = typer.Option(0, "--seed", help="base seed; run r uses the stream (seed, r)"),
    scenario: str = typer.Option("planar", "--scenario", help="scenario name or file"),
    runs_per_state: int = typer.Option(10, "--runs-per-state", min=1, help="runs from each start state"),
    iterations: int = typer.Option(None, "--iterations", min=1, help="override the scenario's iterations"),
) -> None:
    """Table I: 10 runs from each of the 15 start states, 1500 iterations each; the mean policy."""
    from ..core.feature_table import FeatureTableEnv
    from .report import print_beside_paper
    from .table_protocol import run_table_protocol

    console = Console()
    sc = load_scenario(scenario)
    lattice = sc.lattice()
    if features is None:
        raise InputError("pass --features FILE (a feature table, e.g. from `tendril snapshot`)")
    table = load_feature_table(features)
    try:
        env = FeatureTableEnv(lattice, table, sc.virtual_state_indices())
    except ValueError as exc:
        raise InputError(f"feature table {features} does not fit scenario {sc.name!r}: {exc}") from None
    steps = iterations or sc.learning.iterations
    runs = runs_per_state * lattice.n_states
    with progress_bar(console) as bar:
        task = bar.add_task(f"{runs} runs in lock-step", total=steps)
        result = run_table_protocol(lattice, env, sc.learning, seed, runs_per_state, steps,
                                    progress=lambda t: bar.update(task, completed=t) if t % 50 == 0 or t == steps else None)
    write_json(out / "table.json", result.table_json())
    write_json(out / "theta.json", result.theta_json())
    if lattice.n_states == 15 and lattice.n_actions == 6:
        print_beside_paper(result.percent, console)
    console.print(f"wrote {out / 'table.json'} and {out / 'theta.json'}")


def register(app: typer.Typer, experiment_app: typer.Typer) -> None:
    experiment_app.command("planar")(planar)
