"""Building Zenoh sessions the way every Tendril process needs them.

A session's configuration is made of three layers, later ones winning:

1. the project's defaults: the process's mode, multicast scouting off (it
   crosses neither container networks nor most CI sandboxes), and the default
   endpoint ``tcp/127.0.0.1:7447``;
2. an optional Zenoh JSON5 file (``--zenoh-config PATH`` or
   ``TENDRIL_ZENOH_CONFIG``), merged key by key over the defaults, so that TLS,
   mTLS, user/password authentication, access control, QUIC or interface
   binding need no code change (docs/security.md);
3. the endpoints the command was given explicitly (``--connect``, ``--listen``,
   ``TENDRIL_ROUTER_ENDPOINT``), which replace the file's.

The mode is always the process's own: a file cannot make a robot a router.
Relative paths of certificate and key files in the file's ``transport/link/tls``
are taken from the file's own folder, so a folder of certificates with its
config works wherever it is mounted.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from .errors import InputError, Unreachable
from .wire import DEFAULT_ROUTER_ENDPOINT

MODES = ("client", "peer", "router")
# A Zenoh configuration is a few kilobytes; a larger file is a mistake (or /dev/zero).
MAX_CONFIG_BYTES = 1024 * 1024
CONFIG_ENV = "TENDRIL_ZENOH_CONFIG"
# <protocol>/<address>, e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream//tmp/z.sock
ENDPOINT_PATTERN = re.compile(r"^[a-z][a-z0-9-]*/\S+$")
HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
SECURE_PROTOCOLS = ("tls", "quic")
TLS_FILE_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
                 "connect_private_key")


def check_endpoint(endpoint: str) -> str:
    """The endpoint itself, or InputError saying what is wrong with it."""
    if not ENDPOINT_PATTERN.fullmatch(endpoint):
        raise InputError(f"endpoint {endpoint!r} is not of the form <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    protocol, address = endpoint.split("/", 1)
    if protocol in HOST_PORT_PROTOCOLS:
        host, _, port = address.split("#", 1)[0].rpartition(":")
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise InputError(f"endpoint {endpoint!r} needs {protocol}/<host>:<port> with a port in 0..65535")
    return endpoint


def read_config_file(path: Path | str) -> dict[str, Any]:
    """A Zenoh JSON5 configuration file as a dict; InputError for a missing, huge or malformed one.

    Only a regular file of at most MAX_CONFIG_BYTES is read (``/dev/zero`` or a
    FIFO fails at once), before a byte is parsed.
    """
    import json5

    from .files import read_user_file

    path = Path(path)
    text = read_user_file(path, "zenoh config", MAX_CONFIG_BYTES)
    try:
        document = json5.loads(text)
    except ValueError as exc:
        raise InputError(f"zenoh config {path}: not JSON5 ({exc})") from None
    if not isinstance(document, dict):
        raise InputError(f"zenoh config {path}: the top level must be an object, got {type(document).__name__}")
    return document


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``: objects key by key, anything else replaced."""
    merged = copy.deepcopy(dict(base))
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def tls_section(document: dict[str, Any]) -> dict[str, Any] | None:
    """The document's ``transport/link/tls`` object, or None when it has none (or a malformed one,
    which zenoh itself then names)."""
    tls: Any = document
    for key in ("transport", "link", "tls"):
        tls = tls.get(key) if isinstance(tls, dict) else None
    return tls if isinstance(tls, dict) else None


def with_files_beside(document: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``document`` with relative TLS file paths made relative to ``folder`` (the config file's)."""
    tls = tls_section(document)
    if tls is None:
        return document
    resolved = {key: str(folder.absolute() / value) if key in TLS_FILE_KEYS and isinstance(value, str)
                and not Path(value).is_absolute() else value for key, value in tls.items()}
    return merge(document, {"transport": {"link": {"tls": resolved}}})


def config_document(
    mode: str = "client",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    connect_timeout_s: float | None = None,
    config_file: Path | str | None = None,
) -> dict[str, Any]:
    """The merged configuration as a plain dict (see the module docstring for the layers)."""
    if mode not in MODES:
        raise InputError(f"zenoh mode {mode!r} is not one of {', '.join(MODES)}")
    document: dict[str, Any] = {"scouting": {"multicast": {"enabled": False}}}
    if config_file is not None:
        document = merge(document, with_files_beside(read_config_file(config_file), Path(config_file).parent))
    document["mode"] = mode
    role_key = "listen" if mode == "router" else "connect"
    certified = bool((tls_section(document) or {}).get(f"{role_key}_certificate"))
    for key, explicit in (("connect", connect), ("listen", listen)):
        section = document.setdefault(key, {})
        if not isinstance(section, dict):
            raise InputError(f"zenoh config: {key!r} must be an object")
        if explicit:
            section["endpoints"] = [check_endpoint(e) for e in explicit]
        elif key == role_key and not section.get("endpoints"):
            # a file with this side's certificate means TLS: never fall back to cleartext
            section["endpoints"] = [DEFAULT_ROUTER_ENDPOINT.replace("tcp/", "tls/") if certified else DEFAULT_ROUTER_ENDPOINT]
    clear = [e for e in document[role_key].get("endpoints", []) if str(e).split("/", 1)[0] not in SECURE_PROTOCOLS]
    if certified and clear:
        raise InputError(f"the zenoh config names a TLS certificate, but {', '.join(clear)} is not tls/ or quic/: "
                         f"it would {'listen' if mode == 'router' else 'connect'} in clear; use tls/HOST:PORT")
    if connect_timeout_s is not None:
        document["connect"]["timeout_ms"] = round(connect_timeout_s * 1000)
    return document


def zenoh_config(
    mode: str = "client",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    connect_timeout_s: float | None = None,
    config_file: Path | str | None = None,
) -> zenoh.Config:
    """A zenoh.Config from ``config_document(...)``; InputError when Zenoh refuses the file's content.

    ``connect_timeout_s`` makes a client wait that long for its router to come up
    instead of failing at once.
    """
    document = config_document(mode, connect=connect, listen=listen, connect_timeout_s=connect_timeout_s,
                               config_file=config_file)
    return to_zenoh_config(document, config_file)


def to_zenoh_config(document: dict[str, Any], source: Path | str | None = None) -> zenoh.Config:
    """The zenoh.Config of a document made by config_document; ``source`` names its file in errors."""
    try:
        return zenoh.Config.from_json5(json.dumps(document))
    except (zenoh.ZError, ValueError) as exc:
        where = f"zenoh config {source}" if source else "zenoh config"
        raise InputError(f"{where}: zenoh refuses it ({_brief(exc)})") from None


def document_endpoints(document: dict[str, Any]) -> list[str]:
    """The endpoints a session of the document connects to (listens on, for a router)."""
    return list(document["listen" if document["mode"] == "router" else "connect"]["endpoints"])


def is_secured(document: dict[str, Any]) -> bool:
    """Whether every endpoint is TLS or QUIC with mutual authentication: only then is a peer known."""
    secure = all(str(e).split("/", 1)[0] in SECURE_PROTOCOLS for e in document_endpoints(document))
    return secure and (tls_section(document) or {}).get("enable_mtls") is True


def open_session(
    mode: str = "client",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    connect_timeout_s: float | None = None,
    config_file: Path | str | None = None,
) -> zenoh.Session:
    """``zenoh.open`` on ``config_document(...)``, failing with an InputError a user can act on."""
    document = config_document(mode, connect=connect, listen=listen, connect_timeout_s=connect_timeout_s,
                               config_file=config_file)
    return open_document(document, config_file)


def open_document(document: dict[str, Any], source: Path | str | None = None) -> zenoh.Session:
    """``zenoh.open`` on a document from config_document: a process that inspects its configuration
    first (whose certificate, which endpoints) opens the very one it inspected, read once."""
    config, mode = to_zenoh_config(document, source), document["mode"]
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        used = document_endpoints(document)
        where = f"listen on {', '.join(used)}" if mode == "router" else f"connect to {', '.join(used)}"
        hint = "; is a router running there? (`tendril router --listen ENDPOINT`)" if mode == "client" else ""
        if any(e.startswith("tls/") for e in used) and mode == "client":
            hint += "; with tls/, check the certificate, key and CA in the --zenoh-config file"
        failure = Unreachable if mode == "client" else InputError  # a client's router is not there (exit 3)
        raise failure(f"zenoh {mode} cannot {where}: {_brief(exc)}{hint}") from None


def _brief(exc: Exception) -> str:
    return str(exc).split(" at /")[0]  # drop the Rust source location
