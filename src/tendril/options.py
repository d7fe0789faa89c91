"""Command-line options that many commands share, named once."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .zenoh_config import CONFIG_ENV

# ``--zenoh-config PATH`` (or TENDRIL_ZENOH_CONFIG): a Zenoh JSON5 file merged over the defaults.
ZenohConfig = Annotated[Path | None, typer.Option(
    "--zenoh-config", envvar=CONFIG_ENV, dir_okay=False,
    help="Zenoh JSON5 file merged over the defaults: TLS, access control, ... (TENDRIL_ZENOH_CONFIG; docs/security.md)")]


# ``--connect ENDPOINT``: the Zenoh router a command connects to (TENDRIL_ROUTER_ENDPOINT when not given).
Connect = Annotated[str | None, typer.Option("--connect", help="Zenoh router endpoint (TENDRIL_ROUTER_ENDPOINT)")]
