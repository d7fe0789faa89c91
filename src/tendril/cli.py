"""The `tendril` command. Each service adds its own commands through `register(app)`."""

from __future__ import annotations

import importlib
import sys

import typer
from rich.console import Console

from .errors import InputError

app = typer.Typer(
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Tendril: delay-tolerant learning of search policies for continuum robots.",
)
experiment_app = typer.Typer(no_args_is_help=True, help="Reproduce the paper's experiments.")
app.add_typer(experiment_app, name="experiment")

# Service modules register their commands here; each keeps heavy imports
# (sapien, zenoh, fastapi) inside the command so that `tendril --help` is fast.
COMMAND_MODULES = (
    "tendril.experiments.cli",
    "tendril.robot_sim.cli",
    "tendril.learner.cli",
    "tendril.api.cli",
    "tendril.up",
    "tendril.health",
    "tendril.security.cli",
)


def _register_all() -> None:
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that service has no commands yet
                continue
            raise
        module.register(app, experiment_app)


_register_all()


def main() -> None:
    try:
        app()
    except InputError as exc:
        Console(stderr=True).print(f"[bold red]error:[/] {exc}", highlight=False)
        sys.exit(2)
