"""The `tendril` command: the top floor, where every layer's commands come together through `register(app)`."""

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

# Each module registers its commands here and keeps heavy imports (sapien, zenoh,
# fastapi) inside them, so that `tendril --help` is fast.
COMMAND_MODULES = (
    "tendril.experiments.cli",
    "tendril.robot_sim.cli",
    "tendril.learner.cli",
    "tendril.api.cli",
    "tendril.up",
    "tendril.health",
    "tendril.security.cli",
)


for name in COMMAND_MODULES:
    importlib.import_module(name).register(app)


def main() -> None:
    try:
        app()
    except InputError as exc:
        Console(stderr=True).print(f"[bold red]error:[/] {exc}", highlight=False)
        sys.exit(exc.exit_code)
