"""A certificate authority and one certificate per identity, for Zenoh's TLS with mTLS.

Python API (everything raises ``tendril.errors.InputError`` on bad input):

- ``init_ca(dir, *, force=False, days=3650) -> Path``: a new CA in ``dir``
  (``ca.crt``, ``ca.key``); refuses to replace an existing one unless ``force``.
- ``issue(dir, role, name, sans=(), *, ca_dir=None, force=False, days=730) -> Identity``:
  a certificate ``ROLE-NAME.crt`` and key ``ROLE-NAME.key`` in ``dir``, signed by
  the CA in ``ca_dir`` (default ``dir``), recorded in ``dir/identities.json``.
- ``identities(dir) -> list[Identity]``: what ``issue`` recorded, in issue order.
- ``tls_config(dir, identity, *, listen) -> dict``: the ``transport/link/tls``
  block, nested (``{"transport": {"link": {"tls": {...}}}}``) to merge into a
  Zenoh configuration: the router's (``listen=True``) or a client's.
- ``write_zenoh_config(path, config) -> Path``: ``config`` as JSON (valid JSON5),
  mode 0600 from creation, since it names private keys and access rules.

A certificate's subject common name is ``ROLE:NAME`` (``robot:tendril-1``): the
access-control rules of ``tendril.security.acl`` match on it. Keys are EC P-256
in PKCS#8 PEM: rustls (Zenoh's TLS) and every other TLS stack accept them.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from tendril.errors import InputError
from tendril.files import write_new
from tendril.wire import check_robot_id

ROLES = ("router", "robot", "learner", "gateway", "operator", "observer")
CA_CERT = "ca.crt"
CA_KEY = "ca.key"
INDEX = "identities.json"
CA_DAYS = 3650
LEAF_DAYS = 730
# One DNS name of a subjectAltName: labels of letters, digits and '-', no wildcards
# (a wildcard certificate would let one identity pose as many hosts).
DNS_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
DNS_NAME = re.compile(rf"^(?=.{{1,253}}$){DNS_LABEL}(\.{DNS_LABEL})*$")
DEFAULT_SANS = ("localhost", "127.0.0.1")
FLEET = "*"  # robot:* serves any robot id (see common_name)


@dataclass(frozen=True)
class Identity:
    """One issued certificate: its files and the common name access control sees."""

    role: str
    name: str
    cert: Path
    key: Path

    @property
    def common_name(self) -> str:
        return common_name(self.role, self.name)


def common_name(role: str, name: str) -> str:
    """``ROLE:NAME`` after checking both; the subject common name of that identity.

    ``robot:*`` is a fleet certificate: it may serve any robot id, for robots
    whose ids are not known when certificates are issued (containers named
    after their host, ``--scale``). A certificate per robot id is stronger:
    with a fleet certificate one robot can pose as another.
    """
    if role not in ROLES:
        raise InputError(f"role {role!r} is not one of {', '.join(ROLES)}")
    if role == "robot" and name == FLEET:
        return f"{role}:{name}"
    try:
        check_robot_id(name)
    except InputError:
        raise InputError(f"identity name {name!r} is not allowed: use 1 to 64 letters, digits, '_', '.' or '-',"
                         " starting with a letter or digit") from None
    return f"{role}:{name}"


def file_stem(role: str, name: str) -> str:
    """``ROLE-NAME``, the stem of an identity's .crt and .key (``robot-fleet`` for ``robot:*``)."""
    return f"{role}-{'fleet' if name == FLEET else name}"


def identity_files(directory: Path, role: str, name: str) -> Identity:
    """The Identity of ``ROLE:NAME`` with its files in ``directory`` (which need not exist yet)."""
    stem = file_stem(role, name)
    return Identity(role, name, directory / f"{stem}.crt", directory / f"{stem}.key")


def parse_common_name(text: str) -> tuple[str, str]:
    """(role, name) from ``ROLE:NAME``; InputError if it is not one."""
    role, sep, name = text.partition(":")
    if not sep:
        raise InputError(f"identity {text!r} is not of the form ROLE:NAME, e.g. robot:tendril-1")
    common_name(role, name)
    return role, name


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.timezone.utc)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _out_dir(directory: Path | str) -> Path:
    path = Path(directory)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path} is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot make the directory {path}: {exc.strerror or exc}") from None
    return path


def init_ca(directory: Path | str, *, force: bool = False, days: int = CA_DAYS) -> Path:
    """A new CA (``ca.crt`` 0644, ``ca.key`` 0600) in ``directory``; the certificate's path.

    Replacing a CA invalidates every certificate it issued, hence ``force``.
    """
    if days < 1:
        raise InputError(f"CA validity must be at least 1 day, not {days}")
    out = _out_dir(directory)
    if not force and ((out / CA_CERT).exists() or (out / CA_KEY).exists()):
        raise InputError(f"{out} already holds a CA ({CA_CERT}/{CA_KEY}); pass --force to replace it"
                         " (every certificate it issued stops being trusted)")
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Tendril"),
                      x509.NameAttribute(NameOID.COMMON_NAME, "Tendril CA")])
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(name).issuer_name(name).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))  # tolerate clocks a little behind
        .not_valid_after(now + datetime.timedelta(days=days))
        # path_length=0: the CA signs leaf certificates only, never another CA
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    # the key first: a ca.crt without its key would look like a usable CA
    write_new(out / CA_KEY, _key_pem(key), 0o600)
    write_new(out / CA_CERT, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return out / CA_CERT


def load_ca(directory: Path | str) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA certificate and key in ``directory``; InputError naming what is missing or wrong."""
    ca_dir = Path(directory)
    try:
        cert = x509.load_pem_x509_certificate((ca_dir / CA_CERT).read_bytes())
        key = serialization.load_pem_private_key((ca_dir / CA_KEY).read_bytes(), password=None)
    except FileNotFoundError as exc:
        if (ca_dir / CA_CERT).exists():  # a deployment directory: the CA's certificate, rightly without its key
            raise InputError(f"{ca_dir} holds the CA's certificate but not its key; pass the CA's directory"
                             " with --ca") from None
        missing = Path(exc.filename).name
        raise InputError(f"no CA in {ca_dir}: {missing} is missing (run `tendril certs init`)") from None
    except (ValueError, OSError) as exc:  # OSError: e.g. a key this user may not read
        raise InputError(f"the CA in {ca_dir} cannot be read: {exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey) or key.public_key() != cert.public_key():
        raise InputError(f"{ca_dir / CA_KEY} is not the key of {ca_dir / CA_CERT}")
    return cert, key


def _san_entries(sans: Iterable[str]) -> list[x509.GeneralName]:
    entries: list[x509.GeneralName] = []
    for text in [*DEFAULT_SANS, *sans]:
        try:
            entry: x509.GeneralName = x509.IPAddress(ipaddress.ip_address(text))
        except ValueError:
            if not DNS_NAME.fullmatch(text):
                raise InputError(f"subject alternative name {text!r} is neither an IP address nor a DNS name") from None
            entry = x509.DNSName(text.lower())
        if entry not in entries:
            entries.append(entry)
    return entries


def issue(directory: Path | str, role: str, name: str, sans: Iterable[str] = (), *,
          ca_dir: Path | str | None = None, force: bool = False, days: int = LEAF_DAYS) -> Identity:
    """A certificate and key for ``ROLE:NAME`` in ``directory``, recorded in its index.

    ``sans`` adds DNS names or IP addresses to ``DNS:localhost, IP:127.0.0.1``
    (a router in a container needs its service name, e.g. ``router``). When the
    CA lives elsewhere its certificate (never its key) is copied to ``directory``
    so that the directory holds all that a deployment's processes need.
    """
    cn = common_name(role, name)
    if days < 1:
        raise InputError(f"certificate validity must be at least 1 day, not {days}")
    san_entries = _san_entries(sans)
    ca_path = Path(ca_dir) if ca_dir is not None else Path(directory)
    ca_cert, ca_key = load_ca(ca_path)
    out = _out_dir(directory)
    ca_pem = ca_cert.public_bytes(serialization.Encoding.PEM)
    elsewhere = ca_path.resolve() != out.resolve()
    if elsewhere and (out / CA_CERT).exists() and (out / CA_CERT).read_bytes() != ca_pem:
        # replacing it would orphan what was issued there before, and a ca.key beside it
        raise InputError(f"{out / CA_CERT} is another CA's than {ca_path / CA_CERT}; issue into another directory")
    identity = identity_files(out, role, name)
    if not force and (identity.cert.exists() or identity.key.exists()):
        raise InputError(f"{cn} is already issued in {out}; pass --force to replace it")
    now = _now()
    not_after = min(now + datetime.timedelta(days=days), ca_cert.not_valid_after_utc)
    # the router serves TLS and may itself connect to another router; a client only connects
    usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH] if role == "router" \
        else [ExtendedKeyUsageOID.CLIENT_AUTH]
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Tendril"),
                                 x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role),
                                 x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
        .issuer_name(ca_cert.subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectAlternativeName(san_entries), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    if elsewhere:
        write_new(out / CA_CERT, ca_pem, 0o644)
    write_new(identity.key, _key_pem(key), 0o600)
    write_new(identity.cert, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    _record(out, identity, [str(e.value) for e in san_entries], not_after)
    return identity


def _read_index(out: Path) -> list[dict[str, Any]]:
    path = out / INDEX
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
        entries = data["identities"]
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise TypeError
        return entries
    except (ValueError, KeyError, TypeError):
        raise InputError(f"{path} is not an identity index written by `tendril certs issue`") from None


def _record(out: Path, identity: Identity, sans: list[str], not_after: datetime.datetime) -> None:
    # file names relative to the directory: the index stays right when the directory moves
    entry = {"common_name": identity.common_name, "role": identity.role, "name": identity.name,
             "cert": identity.cert.name, "key": identity.key.name, "sans": sans,
             "not_after": not_after.isoformat(timespec="seconds")}
    entries = [e for e in _read_index(out) if e.get("common_name") != identity.common_name] + [entry]
    write_new(out / INDEX, (json.dumps({"identities": entries}, indent=2) + "\n").encode(), 0o644)


def identities(directory: Path | str) -> list[Identity]:
    """The identities ``issue`` recorded in ``directory``, in issue order."""
    out = Path(directory)
    if not (out / INDEX).exists():
        raise InputError(f"no identities in {out}: {INDEX} is missing (run `tendril certs issue`)")
    found = []
    for entry in _read_index(out):
        role, name = parse_common_name(str(entry.get("common_name")))
        found.append(identity_files(out, role, name))
    return found


def _read_certificate(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except FileNotFoundError:
        raise InputError(f"{path} is missing") from None
    except ValueError as exc:
        raise InputError(f"{path} is not a PEM certificate: {exc}") from None


def verify(directory: Path | str, identity: Identity) -> x509.Certificate:
    """The identity's certificate after checking it was signed by the CA of ``directory`` and is current."""
    ca, cert = _read_certificate(Path(directory) / CA_CERT), _read_certificate(identity.cert)
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature) as exc:
        raise InputError(f"{identity.cert} was not issued by {Path(directory) / CA_CERT}: {exc}") from None
    if not cert.not_valid_before_utc <= _now() <= cert.not_valid_after_utc:
        raise InputError(f"{identity.cert} is not valid now"
                         f" (valid {cert.not_valid_before_utc} to {cert.not_valid_after_utc})")
    return cert


def tls_config(directory: Path | str | None, identity: Identity | str, *, listen: bool) -> dict[str, Any]:
    """The ``transport/link/tls`` block for ``identity`` (an Identity or ``ROLE:NAME``).

    ``directory`` is where the files are as the process reading the config sees
    them (a container's mount point, say); it is made absolute because Zenoh
    resolves relative paths against the process's working directory. ``None``
    gives bare file names, for a config file that lies beside them: Tendril
    takes them from the file's folder (zenoh_config.with_files_beside). The files
    are not opened here. ``listen=True`` gives the router's listening side,
    else a client's connecting side; mTLS and name verification are on either way.
    """
    if isinstance(identity, str):
        role, name = parse_common_name(identity)
    else:
        role, name = identity.role, identity.name
    def at(file: str) -> str:
        return file if directory is None else str(Path(directory).absolute() / file)

    side = "listen" if listen else "connect"
    return {"transport": {"link": {"tls": {
        "root_ca_certificate": at(CA_CERT),
        f"{side}_certificate": at(f"{file_stem(role, name)}.crt"),
        f"{side}_private_key": at(f"{file_stem(role, name)}.key"),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }}}}


def write_zenoh_config(path: Path | str, config: Mapping[str, Any]) -> Path:
    """``config`` as indented JSON at ``path``, mode 0600 from creation; replaces an existing file."""
    target = Path(path)
    if target.is_dir():
        raise InputError(f"{target} is a directory; give a file name, e.g. {target / 'zenoh.json5'}")
    target.parent.mkdir(parents=True, exist_ok=True)
    write_new(target, (json.dumps(config, indent=2) + "\n").encode(), 0o600)
    return target
