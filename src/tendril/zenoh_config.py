"""Building Zenoh sessions the way every Tendril process needs them.

Multicast scouting is always off (it crosses neither container networks nor
most CI sandboxes), so peers find each other only through explicit endpoints:
clients connect to the router, the router listens.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import zenoh

from .errors import InputError

MODES = ("client", "peer", "router")
# <protocol>/<address>, e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream//tmp/z.sock
ENDPOINT_PATTERN = re.compile(r"^[a-z][a-z0-9-]*/\S+$")
HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def check_endpoint(endpoint: str) -> str:
    """The endpoint itself, or InputError saying what is wrong with it."""
    if not ENDPOINT_PATTERN.fullmatch(endpoint):
        raise InputError(f"endpoint {endpoint!r} is not of the form <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    protocol, address = endpoint.split("/", 1)
    if protocol in HOST_PORT_PROTOCOLS:
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise InputError(f"endpoint {endpoint!r} needs {protocol}/<host>:<port> with a port in 0..65535")
    return endpoint


def zenoh_config(
    mode: str = "client",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    connect_timeout_s: float | None = None,
) -> zenoh.Config:
    """A Config with the given mode and endpoints and multicast scouting off.

    ``connect_timeout_s`` makes a client wait that long for its router to come up
    instead of failing at once.
    """
    if mode not in MODES:
        raise InputError(f"zenoh mode {mode!r} is not one of {', '.join(MODES)}")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        config.insert_json5("connect/endpoints", json.dumps([check_endpoint(e) for e in connect]))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps([check_endpoint(e) for e in listen]))
    if connect_timeout_s is not None:
        config.insert_json5("connect/timeout_ms", str(round(connect_timeout_s * 1000)))
    return config


def open_session(
    mode: str = "client",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    connect_timeout_s: float | None = None,
) -> zenoh.Session:
    """``zenoh.open`` on ``zenoh_config(...)``, failing with an InputError a user can act on."""
    config = zenoh_config(mode, connect=connect, listen=listen, connect_timeout_s=connect_timeout_s)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = f"connect to {', '.join(connect)}" if connect else f"listen on {', '.join(listen)}"
        reason = str(exc).split(" at /")[0]  # drop the Rust source location
        hint = "; is a router running there? (`tendril router --listen ENDPOINT`)" if connect and mode == "client" else ""
        raise InputError(f"zenoh {mode} cannot {where}: {reason}{hint}") from None
