"""Self-contained folders of one identity each, for processes that mount only their own key.

A bundle folder holds ``ca.crt``, the identity's certificate and key, and
``zenoh.json5`` naming them by relative paths, which Tendril (and zenohd run
from that folder) resolve against the folder itself: mounted anywhere, at
``/certs`` in a container say, it works as it is. ``deployment`` makes the
bundles of a compose deployment from one CA, once; a second run issues only
what is missing and rewrites the configs (the router's access control then
names every identity of the CA's folder).

Python API: ``bundle(pki, identity, out, *, sans=(), acl=False, base=None) -> Path``
and ``deployment(out, *, router_sans, learners, robots, base=None) -> dict[str, Path]``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from ..errors import InputError
from ..zenoh_config import merge, read_config_file
from .acl import access_control
from .certs import (
    CA_CERT,
    FLEET,
    INDEX,
    _write_new,
    file_stem,
    identities,
    init_ca,
    issue,
    parse_common_name,
    verify,
    write_zenoh_config,
)

CONFIG_NAME = "zenoh.json5"


def bundle(pki: Path, identity: str, out: Path, *, sans: Iterable[str] = (), acl: bool = False,
           base: Path | None = None) -> Path:
    """The folder ``out`` for ``ROLE:NAME``: issued in ``pki`` first if it is not yet; its zenoh.json5.

    ``acl`` adds the access control of every identity of ``pki`` (the router's
    bundle); ``base`` is a Zenoh file merged under the result (a router's
    plugins, listen endpoints, admin space).
    """
    role, name = parse_common_name(identity)
    if acl and role != "router":
        raise InputError("--acl is for the router's bundle only: access control is enforced by the router")
    issued = {i.common_name: i for i in identities(pki)} if (pki / INDEX).exists() else {}
    found = issued.get(identity) or issue(pki, role, name, sans)
    verify(pki, found)
    out.mkdir(parents=True, exist_ok=True)
    stem = file_stem(role, name)
    _write_new(out / CA_CERT, (pki / CA_CERT).read_bytes(), 0o644)
    _write_new(out / f"{stem}.crt", found.cert.read_bytes(), 0o644)
    _write_new(out / f"{stem}.key", found.key.read_bytes(), 0o600)
    side = "listen" if role == "router" else "connect"
    config = {"transport": {"link": {"tls": {
        "root_ca_certificate": CA_CERT, f"{side}_certificate": f"{stem}.crt", f"{side}_private_key": f"{stem}.key",
        "enable_mtls": True, "verify_name_on_connect": True}}}}
    if acl:
        config = merge(config, access_control(identities(pki)))
    if base is not None:
        config = merge(read_config_file(base), config)
    return write_zenoh_config(out / CONFIG_NAME, config)


def deployment(out: Path, *, router_sans: Sequence[str] = ("router",), learners: Sequence[str] = ("learner-1",),
               robots: Sequence[str] = (FLEET,), base: Path | None = None) -> dict[str, Path]:
    """A CA in ``out/ca`` (made once) and one bundle folder per identity; {folder name: config}.

    Folders: ``router``, ``robot`` (the fleet certificate) or ``robot-ID``,
    ``learner`` (one learner) or ``learner-ID``, ``gateway``, ``operator``, ``observer``.
    """
    pki = out / "ca"
    if not (pki / CA_CERT).exists():
        init_ca(pki)
    wanted = [("router", "router", tuple(router_sans))]
    wanted += [("robot", r, ()) for r in robots] + [("learner", name, ()) for name in learners]
    wanted += [("gateway", "gateway", ()), ("operator", "operator", ()), ("observer", "observer", ())]
    written = {}
    for role, name, sans in reversed(wanted):  # the router last, when every identity is issued
        folder = _folder(role, name, robots, learners)
        written[folder] = bundle(pki, f"{role}:{name}", out / folder, sans=sans, acl=role == "router",
                                 base=base if role == "router" else None)
    return written


def _folder(role: str, name: str, robots: Sequence[str], learners: Sequence[str]) -> str:
    if role == "robot":
        return "robot" if len(robots) == 1 else file_stem(role, name)
    if role == "learner":
        return "learner" if len(learners) == 1 else file_stem(role, name)
    return role
