"""The CA, issued certificates, their files and the Zenoh fragments built from them (no network)."""

import ipaddress
import json
import os
import stat
import subprocess
import sys

import json5
import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from tendril.errors import InputError
from tendril.security import acl, certs
from tendril.zenoh_config import merge


def mode(path):
    return stat.S_IMODE(path.stat().st_mode)


def load(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


@pytest.fixture()
def pki(tmp_path):
    certs.init_ca(tmp_path)
    return tmp_path


def test_keys_are_private_from_creation_even_with_an_open_umask(tmp_path, monkeypatch):
    # A key written first and chmod-ed after would be world-readable for a moment:
    # look at each file's mode as it is opened, before a byte is written.
    opened = []
    real_open = os.open

    def spy(path, flags, *args, **kwargs):
        fd = real_open(path, flags, *args, **kwargs)
        opened.append((os.path.basename(path), stat.S_IMODE(os.fstat(fd).st_mode), os.fstat(fd).st_size))
        return fd

    monkeypatch.setattr(os, "open", spy)
    old_umask = os.umask(0)  # so that only the mode given at creation protects the key
    try:
        certs.init_ca(tmp_path)
        identity = certs.issue(tmp_path, "robot", "tendril-1")
        certs.write_zenoh_config(tmp_path / "zenoh.json5", certs.tls_config(tmp_path, identity, listen=False))
    finally:
        os.umask(old_umask)
    secret = [(name, m, size) for name, m, size in opened if ".key." in name or "zenoh.json5" in name]
    assert len(secret) == 3 and all(m == 0o600 and size == 0 for _, m, size in secret), secret
    for path in (tmp_path / "ca.key", identity.key, tmp_path / "zenoh.json5"):
        assert mode(path) == 0o600, path
    assert mode(tmp_path / "ca.crt") == 0o644 and mode(identity.cert) == 0o644
    assert not list(tmp_path.glob(".*.tmp")), "temporary files are renamed, never left behind"


def test_a_certificate_names_role_and_id_and_chains_to_the_ca(pki):
    identity = certs.issue(pki, "robot", "tendril-1", sans=["router", "10.1.2.3", "::1", "Robot.Example"])
    assert identity.common_name == "robot:tendril-1"
    assert (identity.cert.name, identity.key.name) == ("robot-tendril-1.crt", "robot-tendril-1.key")
    cert, ca = load(identity.cert), load(pki / "ca.crt")
    assert [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)] == ["robot:tendril-1"]
    cert.verify_directly_issued_by(ca)  # raises if the CA did not sign it
    assert certs.verify(pki, identity) == cert
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert sans.get_values_for_type(x509.DNSName) == ["localhost", "router", "robot.example"]
    assert sans.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address(a)
                                                         for a in ("127.0.0.1", "10.1.2.3", "::1")]
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    key = serialization.load_pem_private_key(identity.key.read_bytes(), password=None)
    assert key.public_key() == cert.public_key()
    # a client certificate cannot serve TLS; only the router's can
    usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert list(usages) == [ExtendedKeyUsageOID.CLIENT_AUTH]
    router = load(certs.issue(pki, "router", "main").cert)
    assert ExtendedKeyUsageOID.SERVER_AUTH in router.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value


def test_validity_is_years_for_the_ca_and_never_beyond_it_for_certificates(tmp_path):
    ca = load(certs.init_ca(tmp_path, days=400))
    assert (ca.not_valid_after_utc - ca.not_valid_before_utc).days == 400
    cert = load(certs.issue(tmp_path, "learner", "l1", days=10_000).cert)
    assert cert.not_valid_after_utc == ca.not_valid_after_utc


def test_a_certificate_of_another_ca_does_not_verify(pki, tmp_path_factory):
    other = tmp_path_factory.mktemp("other")
    certs.init_ca(other)
    stranger = certs.issue(other, "robot", "tendril-1")
    with pytest.raises(InputError, match="was not issued by"):
        certs.verify(pki, stranger)
    stranger.cert.write_text("not a certificate")
    with pytest.raises(InputError, match="is not a PEM certificate"):
        certs.verify(pki, stranger)
    stranger.cert.unlink()
    with pytest.raises(InputError, match="robot-tendril-1.crt is missing"):
        certs.verify(pki, stranger)


@pytest.mark.parametrize("role, name, sans, message", [
    ("admin", "x", (), "role 'admin' is not one of router, robot"),
    ("robot", "tendril/2", (), "identity name 'tendril/2' is not allowed"),
    ("learner", "*", (), "identity name '\\*' is not allowed"),  # only robots have a fleet (robot:*)
    ("robot", "", (), "identity name '' is not allowed"),
    ("robot", "a" * 65, (), "is not allowed"),
    ("robot", "tendril-1", ("*.example.com",), "neither an IP address nor a DNS name"),
    ("robot", "tendril-1", ("bad name",), "neither an IP address nor a DNS name"),
])
def test_bad_roles_ids_and_names_are_refused_before_anything_is_written(pki, role, name, sans, message):
    before = sorted(p.name for p in pki.iterdir())
    with pytest.raises(InputError, match=message):
        certs.issue(pki, role, name, sans)
    assert sorted(p.name for p in pki.iterdir()) == before


def test_nothing_is_overwritten_without_force(pki):
    ca_before = (pki / "ca.crt").read_bytes()
    with pytest.raises(InputError, match="already holds a CA"):
        certs.init_ca(pki)
    assert (pki / "ca.crt").read_bytes() == ca_before
    first = certs.issue(pki, "gateway", "gw")
    key_before = first.key.read_bytes()
    with pytest.raises(InputError, match="gateway:gw is already issued"):
        certs.issue(pki, "gateway", "gw")
    assert first.key.read_bytes() == key_before
    again = certs.issue(pki, "gateway", "gw", force=True)
    assert again.key.read_bytes() != key_before
    assert [i.common_name for i in certs.identities(pki)] == ["gateway:gw"]  # recorded once
    certs.init_ca(pki, force=True)
    assert (pki / "ca.crt").read_bytes() != ca_before
    with pytest.raises(InputError, match="was not issued by"):
        certs.verify(pki, again)  # a new CA disowns the old certificates


def test_a_ca_kept_elsewhere_lends_its_certificate_but_never_its_key(pki, tmp_path_factory):
    out = tmp_path_factory.mktemp("deployment")
    identity = certs.issue(out, "observer", "o1", ca_dir=pki)
    assert (out / "ca.crt").read_bytes() == (pki / "ca.crt").read_bytes()
    assert not (out / "ca.key").exists()
    certs.verify(out, identity)
    with pytest.raises(InputError, match="no CA in .*ca.crt is missing"):
        certs.issue(out / "empty", "observer", "o2")
    other = tmp_path_factory.mktemp("other-ca")
    certs.init_ca(other)
    with pytest.raises(InputError, match="is another CA's than"):
        certs.issue(out, "observer", "o3", ca_dir=other)  # would orphan o1
    certs.verify(out, identity)
    with pytest.raises(InputError, match="holds the CA's certificate but not its key; pass .* with --ca"):
        certs.issue(out, "observer", "o2")  # out has no CA key of its own


def test_the_index_lists_identities_with_relative_file_names(pki):
    certs.issue(pki, "robot", "tendril-1")
    certs.issue(pki, "learner", "l1", sans=["learner"])
    index = json.loads((pki / "identities.json").read_text())
    assert [(e["common_name"], e["cert"], e["key"]) for e in index["identities"]] == [
        ("robot:tendril-1", "robot-tendril-1.crt", "robot-tendril-1.key"),
        ("learner:l1", "learner-l1.crt", "learner-l1.key")]
    assert index["identities"][1]["sans"] == ["localhost", "127.0.0.1", "learner"]
    assert [i.common_name for i in certs.identities(pki)] == ["robot:tendril-1", "learner:l1"]
    (pki / "identities.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="is not an identity index"):
        certs.identities(pki)


def test_tls_blocks_name_the_listening_or_connecting_side(pki):
    router = certs.issue(pki, "router", "main")
    listen = certs.tls_config(pki, router, listen=True)["transport"]["link"]["tls"]
    assert listen == {"root_ca_certificate": str(pki / "ca.crt"), "listen_certificate": str(router.cert),
                      "listen_private_key": str(router.key), "enable_mtls": True, "verify_name_on_connect": True}
    connect = certs.tls_config("/certs", "robot:tendril-1", listen=False)["transport"]["link"]["tls"]
    assert connect["connect_certificate"] == "/certs/robot-tendril-1.crt"
    assert connect["connect_private_key"] == "/certs/robot-tendril-1.key"
    assert "listen_certificate" not in connect
    with pytest.raises(InputError, match="ROLE:NAME"):
        certs.tls_config(pki, "tendril-1", listen=False)


def test_written_configs_are_json5_zenoh_accepts(pki, tmp_path):
    identities = [certs.issue(pki, role, name) for role, name in
                  [("router", "main"), ("robot", "tendril-1"), ("learner", "l1"), ("observer", "o1")]]
    merged = merge(merge({"mode": "router", "transport": {"link": {"tx": {"lease": 1}}}},
                         certs.tls_config(pki, identities[0], listen=True)), acl.access_control(identities))
    assert merged["transport"]["link"]["tx"] == {"lease": 1}  # the tls block nests where Zenoh wants it
    path = certs.write_zenoh_config(tmp_path / "router.json5", merged)
    assert json5.loads(path.read_text()) == merged
    config = zenoh.Config.from_file(str(path))
    assert json.loads(config.get_json("access_control/default_permission")) == "deny"
    assert json.loads(config.get_json("transport/link/tls/enable_mtls")) is True
    with pytest.raises(InputError, match="is a directory"):
        certs.write_zenoh_config(tmp_path, merged)


def test_the_cli_writes_a_ca_certificates_and_the_acl(tmp_path):
    from typer.testing import CliRunner

    from tendril.cli import app

    def tendril(*args):
        result = CliRunner().invoke(app, ["certs", *args])
        assert result.exit_code == 0, (result.output, result.exception)

    out = tmp_path / "certs"
    tendril("init", "--out", str(out))
    tendril("issue", "--out", str(out), "--role", "robot", "--name", "tendril-1")
    tendril("issue", "--out", str(out), "--role", "router", "--name", "main", "--san", "router")
    tendril("acl", "--out", str(out / "acl.json5"))
    fragment = json5.loads((out / "acl.json5").read_text())
    assert [s["cert_common_names"] for s in fragment["access_control"]["subjects"]] == [["robot:tendril-1"]]
    assert mode(out / "acl.json5") == 0o600
    tendril("config", "--dir", str(out), "--identity", "router:main", "--acl", "--files-at", "/certs",
            "--out", str(out / "router.json5"))
    written = json5.loads((out / "router.json5").read_text())
    assert written["transport"]["link"]["tls"]["listen_certificate"] == "/certs/router-main.crt"
    assert written["access_control"] == fragment["access_control"]
    assert "router" in load(out / "router-main.crt").extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value.get_values_for_type(x509.DNSName)


@pytest.mark.parametrize("args, message", [
    (["init"], "already holds a CA"),
    (["issue", "--role", "pilot", "--name", "x"], "role 'pilot' is not one of"),
])
def test_the_cli_refuses_bad_input_in_words_not_a_traceback(pki, args, message):
    done = subprocess.run([sys.executable, "-m", "tendril", "certs", *args, "--out", str(pki)],
                          capture_output=True, text=True, timeout=60)
    said = " ".join(done.stderr.split())  # rich wraps the line at the terminal's width
    assert done.returncode == 2 and said.startswith("error: ") and message in said and "Traceback" not in said
