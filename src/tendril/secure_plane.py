"""A secured Zenoh plane for a one-machine deployment: a CA, one identity per process, their configs.

`tendril up` uses it to run router, robots, learner and gateway over ``tls/``
with mutual authentication and the access control of ``tendril.security.acl``.
Everything lives in one folder (``DATA/pki``), made once and reused: a second
`tendril up` on the same data issues only the identities that are missing, so
certificates handed to operators stay valid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .security.acl import access_control
from .errors import InputError
from .security.certs import (CA_CERT, Identity, identities, identity_files, init_ca, issue, tls_config, verify,
                             write_zenoh_config)
from .zenoh_config import merge

GATEWAY_ID = "gateway"
OPERATOR_ID = "operator"
OBSERVER_ID = "observer"
ROUTER_ID = "router"


@dataclass(frozen=True)
class SecurePlane:
    """The files of a secured plane in ``folder``; ``prepare()`` makes whatever is missing."""

    folder: Path
    endpoint: str  # tls/127.0.0.1:PORT
    robots: tuple[str, ...]
    learner_id: str

    def wanted(self) -> list[tuple[str, str]]:
        """(role, name) of every identity this deployment needs, the router first."""
        return [("router", ROUTER_ID), *(("robot", r) for r in self.robots), ("learner", self.learner_id),
                ("gateway", GATEWAY_ID), ("operator", OPERATOR_ID), ("observer", OBSERVER_ID)]

    def prepare(self) -> None:
        """A CA (once), the missing certificates, and every process's Zenoh config, rewritten each time."""
        if not (self.folder / CA_CERT).exists():
            init_ca(self.folder)
        issued = {(i.role, i.name) for i in identities(self.folder)} if (self.folder / "identities.json").exists() \
            else set()
        for role, name in self.wanted():
            if (role, name) not in issued:
                issue(self.folder, role, name)
                continue
            try:  # issued before: still there, still this CA's and still current?
                verify(self.folder, self.identity(role, name))
            except InputError:
                issue(self.folder, role, name, force=True)
        everyone = identities(self.folder)
        router = self.identity("router", ROUTER_ID)
        write_zenoh_config(self.config("router", ROUTER_ID), merge(
            tls_config(self.folder, router, listen=True),
            {"listen": {"endpoints": [self.endpoint]}, **access_control(everyone)}))
        for role, name in self.wanted()[1:]:
            write_zenoh_config(self.config(role, name), merge(
                tls_config(self.folder, self.identity(role, name), listen=False),
                {"connect": {"endpoints": [self.endpoint]}}))

    def identity(self, role: str, name: str) -> Identity:
        return identity_files(self.folder, role, name)

    def config(self, role: str, name: str) -> Path:
        """The Zenoh config file of that identity (``--zenoh-config`` / TENDRIL_ZENOH_CONFIG)."""
        return self.folder / "zenoh" / f"{role}-{name}.json5"


def secure_plane(data: Path, router_port: int, robots: Sequence[str], learner_id: str) -> SecurePlane:
    """The plane of `tendril up --data DATA`, its files prepared."""
    plane = SecurePlane(data / "pki", f"tls/127.0.0.1:{router_port}", tuple(robots), learner_id)
    plane.prepare()
    return plane
