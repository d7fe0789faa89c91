"""A secured Zenoh plane for a one-machine deployment: a CA, one identity per process, their configs.

`tendril up` uses it to run router, robots, learner and gateway over ``tls/``
with mutual authentication and the access control of ``tendril.security.acl``.
It is the compose deployment's layout (``tendril.security.bundle.deployment``)
in ``DATA/pki``, with the router's endpoint in every config and one identity
per robot: ``DATA/pki/ca`` holds the CA, and each identity's folder its
certificate, its key and its ``zenoh.json5``. Made once and reused: a second
`tendril up` on the same data issues only what is missing or no longer valid,
so certificates handed to operators stay valid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tendril.security.bundle import (CA_FOLDER, CONFIG_NAME, GATEWAY_ID, OBSERVER_ID, OPERATOR_ID, ROUTER_ID, deployment,
                              folder_of)
from tendril.security.certs import Identity, identity_files

__all__ = ["GATEWAY_ID", "OBSERVER_ID", "OPERATOR_ID", "ROUTER_ID", "SecurePlane", "secure_plane"]


@dataclass(frozen=True)
class SecurePlane:
    """The files of a secured plane in ``folder``; ``prepare()`` makes whatever is missing."""

    folder: Path
    endpoint: str  # tls/127.0.0.1:PORT
    robots: tuple[str, ...]
    learner_id: str

    def prepare(self) -> None:
        """The CA (once), the missing or invalid certificates, and every process's Zenoh config."""
        deployment(self.folder, router_sans=(), learners=(self.learner_id,), robots=self.robots,
                   endpoint=self.endpoint)

    @property
    def ca(self) -> Path:
        """The CA's folder: its certificate and key, and every identity as issued."""
        return self.folder / CA_FOLDER

    def identity(self, role: str, name: str) -> Identity:
        return identity_files(self.ca, role, name)

    def config(self, role: str, name: str) -> Path:
        """The Zenoh config file of that identity (``--zenoh-config`` / TENDRIL_ZENOH_CONFIG)."""
        return self.folder / folder_of(role, name, self.robots, (self.learner_id,)) / CONFIG_NAME


def secure_plane(data: Path, router_port: int, robots: Sequence[str], learner_id: str) -> SecurePlane:
    """The plane of `tendril up --data DATA`, its files prepared."""
    plane = SecurePlane(data / "pki", f"tls/127.0.0.1:{router_port}", tuple(robots), learner_id)
    plane.prepare()
    return plane
