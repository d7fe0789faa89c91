"""Whose certificate a process connects with, checked against the ids it is about to serve.

Access control is written per id (robot X may serve only tendril/X/...), so a robot or learner
started with another identity's certificate would connect, print that it is ready, and then be
denied everything. It is refused at start instead, with the names on both sides.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.x509.oid import NameOID

from tendril.errors import InputError
from tendril.zenoh_config import tls_section
from .certs import FLEET, parse_common_name


def connecting_identity(document: dict[str, Any]) -> tuple[str, str] | None:
    """(role, name) on the certificate a Zenoh config connects with, or None without one."""
    path = (tls_section(document) or {}).get("connect_certificate")
    if not path:
        return None
    try:
        cert = x509.load_pem_x509_certificate(Path(path).read_bytes())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the certificate {path}: {exc}") from None
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not names:
        raise InputError(f"the certificate {path} has no common name; issue it with `tendril certs issue`")
    return parse_common_name(str(names[0].value))


def check_serves(document: dict[str, Any], role: str, ids: Iterable[str]) -> None:
    """InputError unless the config's certificate (if any) is a ``role`` identity covering every id."""
    identity = connecting_identity(document)
    if identity is None:
        return
    held_role, name = identity
    wrong = [i for i in ids if held_role != role or (name != i and not (role == "robot" and name == FLEET))]
    if wrong:
        raise InputError(f"the certificate is {held_role}:{name}, which cannot serve {role} "
                         f"{', '.join(wrong)}: access control would deny it; use that id or its own certificate")
