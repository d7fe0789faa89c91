"""Command-line options that many commands share, named once."""

from __future__ import annotations

import typer

from .zenoh_config import CONFIG_ENV


def zenoh_config_option() -> typer.models.OptionInfo:
    """``--zenoh-config PATH`` (or TENDRIL_ZENOH_CONFIG): a Zenoh JSON5 file merged over the defaults."""
    return typer.Option(None, "--zenoh-config", envvar=CONFIG_ENV, dir_okay=False,
                        help="Zenoh JSON5 file merged over the defaults: TLS, access control, ... "
                             "(TENDRIL_ZENOH_CONFIG; docs/security.md)")
