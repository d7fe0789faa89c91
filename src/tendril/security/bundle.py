"""Self-contained folders of one identity each, for processes that mount only their own key.

A bundle folder holds ``ca.crt``, the identity's certificate and key, and
``zenoh.json5`` naming them by relative paths, which Tendril (and zenohd run
from that folder) resolve against the folder itself: mounted anywhere, at
``/certs`` in a container say, it works as it is. ``deployment`` makes the
bundles of a compose deployment from one CA, once; a second run issues only
what is missing and rewrites the configs (the router's access control then
names every identity of the CA's folder).

Python API: ``bundle(pki, identity, out, *, sans=(), acl=False, base=None, endpoint=None) -> Path``
and ``deployment(out, *, router_sans, learners, robots, base=None, endpoint=None) -> dict[str, Path]``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from tendril.errors import InputError
from tendril.files import write_new
from tendril.zenoh_config import merge, read_config_file
from .acl import router_access_control
from .certs import (
    CA_CERT,
    FLEET,
    INDEX,
    Identity,
    file_stem,
    identities,
    init_ca,
    issue,
    parse_common_name,
    tls_config,
    verify,
    write_zenoh_config,
)

CONFIG_NAME = "zenoh.json5"
CA_FOLDER = "ca"
ROUTER_ID, GATEWAY_ID, OPERATOR_ID, OBSERVER_ID = "router", "gateway", "operator", "observer"


def bundle(pki: Path, identity: str, out: Path, *, sans: Iterable[str] = (), acl: bool = False,
           base: Path | None = None, endpoint: str | None = None) -> Path:
    """The folder ``out`` for ``ROLE:NAME``, issued in ``pki`` first; its zenoh.json5.

    An identity not issued yet is issued; one whose certificate is gone, expired
    or from another CA is issued again; any other is kept, so certificates handed
    out stay valid. ``acl`` adds the access control of every identity of ``pki``
    (the router's bundle); ``base`` is a Zenoh file merged under the result (a
    router's plugins, listen endpoints, admin space); ``endpoint`` is where the
    router listens, or where a client connects.
    """
    role, name = parse_common_name(identity)
    found = current_identity(pki, role, name, sans)
    out.mkdir(parents=True, exist_ok=True)
    stem = file_stem(role, name)
    write_new(out / CA_CERT, (pki / CA_CERT).read_bytes(), 0o644)
    write_new(out / f"{stem}.crt", found.cert.read_bytes(), 0o644)
    write_new(out / f"{stem}.key", found.key.read_bytes(), 0o600)
    config = tls_config(None, found, listen=role == "router")
    if acl:
        config = merge(config, router_access_control(role, identities(pki)))
    if endpoint is not None:
        config = merge(config, {"listen" if role == "router" else "connect": {"endpoints": [endpoint]}})
    if base is not None:
        config = merge(read_config_file(base), config)
    return write_zenoh_config(out / CONFIG_NAME, config)


def current_identity(pki: Path, role: str, name: str, sans: Iterable[str] = ()) -> Identity:
    """``ROLE:NAME`` of ``pki`` as it stands if it verifies, else (re-)issued."""
    issued = {(i.role, i.name): i for i in identities(pki)} if (pki / INDEX).exists() else {}
    if (role, name) not in issued:
        return issue(pki, role, name, sans)
    try:  # still there, still this CA's and still current?
        verify(pki, issued[role, name])
        return issued[role, name]
    except InputError:
        return issue(pki, role, name, sans, force=True)


def deployment(out: Path, *, router_sans: Sequence[str] = ("router",), learners: Sequence[str] = ("learner-1",),
               robots: Sequence[str] = (FLEET,), base: Path | None = None,
               endpoint: str | None = None) -> dict[str, Path]:
    """A CA in ``out/ca`` (made once) and one bundle folder per identity; {folder name: config}.

    Folders: ``router``, ``robot`` (the fleet certificate) or ``robot-ID``,
    ``learner`` (one learner) or ``learner-ID``, ``gateway``, ``operator``, ``observer``
    (``folder_of``). ``endpoint`` goes into every config (see ``bundle``).
    """
    pki = out / CA_FOLDER
    if not (pki / CA_CERT).exists():
        init_ca(pki)
    wanted = [("router", ROUTER_ID, tuple(router_sans))]
    wanted += [("robot", r, ()) for r in robots] + [("learner", name, ()) for name in learners]
    wanted += [("gateway", GATEWAY_ID, ()), ("operator", OPERATOR_ID, ()), ("observer", OBSERVER_ID, ())]
    written = {}
    for role, name, sans in reversed(wanted):  # the router last, when every identity is issued
        folder = folder_of(role, name, robots, learners)
        written[folder] = bundle(pki, f"{role}:{name}", out / folder, sans=sans, acl=role == "router",
                                 base=base if role == "router" else None, endpoint=endpoint)
    return written


def folder_of(role: str, name: str, robots: Sequence[str], learners: Sequence[str]) -> str:
    """The bundle folder of ``ROLE:NAME`` in a deployment of these robots and learners."""
    if role == "robot":
        return "robot" if len(robots) == 1 else file_stem(role, name)
    if role == "learner":
        return "learner" if len(learners) == 1 else file_stem(role, name)
    return role
