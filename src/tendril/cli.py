"""The `tendril` command: the top floor, where every layer's commands come together through `register(app)`."""

from __future__ import annotations

import importlib
import signal
import sys
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from . import __version__
from .errors import InputError
from .processes import Interrupted, install_stop_signals


def _hide_flag_types() -> None:
    """typer (0.29) prints "<bool>" beside every flag, though a flag takes no value: print nothing there."""
    option = getattr(getattr(typer, "core", None), "TyperOption", None)
    shown = getattr(option, "display_type_rich", None)
    if shown is None:  # another typer: nothing to hide
        return

    def display_type_rich(self, ctx):
        return None if getattr(self, "is_flag", False) else shown(self, ctx)

    option.display_type_rich = display_type_rich


_hide_flag_types()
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
    "tendril.echo",
    "tendril.watch",
    "tendril.security.cli",
)


def _print_version(wanted: bool) -> None:
    if wanted:
        print(f"tendril {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                                help="Print the version and exit.")] = False) -> None:
    pass


for name in COMMAND_MODULES:
    importlib.import_module(name).register(app)


def main() -> None:
    install_stop_signals()
    try:
        app()
    except InputError as exc:
        # the message is text, not markup: "[baseline]" or a bracketed id must print as it is
        Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
        sys.exit(exc.exit_code)
    except Interrupted as exc:  # the with-blocks have stopped every process this command started
        Console(stderr=True).print(f"interrupted ({signal.Signals(exc.signum).name}): stopped", highlight=False)
        sys.exit(128 + exc.signum)
