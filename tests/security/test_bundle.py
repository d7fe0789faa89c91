"""Bundles: one identity's folder, mountable anywhere; a deployment's bundles made once from one CA."""

import json

import pytest

from tendril.errors import InputError
from tendril.security.acl import access_control
from tendril.security.bundle import deployment
from tendril.security.certs import common_name, identities, verify
from tendril.zenoh_config import config_document


def test_a_deployment_gives_each_identity_its_own_folder_and_only_its_own_key(tmp_path):
    configs = deployment(tmp_path / "pki")
    assert set(configs) == {"router", "robot", "learner", "gateway", "operator", "observer"}
    for folder, config in configs.items():
        keys = sorted(p.name for p in config.parent.glob("*.key"))
        assert len(keys) == 1 and keys[0].startswith(folder if folder != "robot" else "robot-fleet"), keys
        assert (config.parent / keys[0]).stat().st_mode & 0o777 == 0o600
        assert (config.parent / "ca.crt").read_bytes() == (tmp_path / "pki" / "ca" / "ca.crt").read_bytes()
    assert list((tmp_path / "pki").glob("*/ca.key")) == [tmp_path / "pki" / "ca" / "ca.key"]  # the CA's alone


def test_a_bundle_works_wherever_it_is_mounted(tmp_path):
    configs = deployment(tmp_path / "pki")
    moved = tmp_path / "elsewhere" / "certs"
    moved.parent.mkdir()
    configs["learner"].parent.rename(moved)
    tls = config_document("client", config_file=moved / "zenoh.json5")["transport"]["link"]["tls"]
    assert tls["connect_certificate"] == str(moved / "learner-learner-1.crt")
    assert tls["root_ca_certificate"] == str(moved / "ca.crt")
    assert tls["enable_mtls"] is True


def test_a_second_run_keeps_the_ca_and_the_certificates(tmp_path):
    deployment(tmp_path / "pki")
    ca = (tmp_path / "pki" / "ca" / "ca.crt").read_bytes()
    robot = (tmp_path / "pki" / "robot" / "robot-fleet.crt").read_bytes()
    deployment(tmp_path / "pki", learners=("learner-1", "learner-2"))
    assert (tmp_path / "pki" / "ca" / "ca.crt").read_bytes() == ca
    assert (tmp_path / "pki" / "robot" / "robot-fleet.crt").read_bytes() == robot
    assert (tmp_path / "pki" / "learner-learner-2" / "zenoh.json5").is_file()
    # the router's access control names the identities issued since
    router = json.loads((tmp_path / "pki" / "router" / "zenoh.json5").read_text())
    names = {cn for s in router["access_control"]["subjects"] for cn in s["cert_common_names"]}
    assert {"learner:learner-1", "learner:learner-2", "robot:*"} <= names


def test_the_fleet_certificate_serves_any_robot_and_nothing_else(tmp_path):
    deployment(tmp_path / "pki")
    fleet = next(i for i in identities(tmp_path / "pki" / "ca") if i.role == "robot")
    assert fleet.common_name == "robot:*" and fleet.cert.name == "robot-fleet.crt"
    verify(tmp_path / "pki" / "ca", fleet)
    rules = {r["id"]: r for r in access_control([fleet])["access_control"]["rules"]}
    assert rules["robot:*/publish"]["key_exprs"] == ["tendril/*/camera", "tendril/*/state"]
    assert all("learner/jobs" not in k and "runs" not in k for r in rules.values() for k in r["key_exprs"])
    with pytest.raises(InputError):
        common_name("learner", "*")  # only robots have a fleet


def test_the_router_bundle_alone_carries_access_control(tmp_path):
    configs = deployment(tmp_path / "pki")
    for folder, config in configs.items():
        has_acl = "access_control" in json.loads(config.read_text())
        assert has_acl == (folder == "router"), folder


def test_tendril_up_reissues_a_certificate_that_is_gone_or_from_another_ca(tmp_path):
    from tendril.secure_plane import SecurePlane

    plane = SecurePlane(tmp_path / "pki", "tls/127.0.0.1:7447", ("tendril-1",), "learner-1")
    plane.prepare()
    learner = plane.identity("learner", "learner-1")
    kept = plane.identity("gateway", "gateway").cert.read_bytes()
    learner.cert.unlink()
    plane.prepare()  # a second `tendril up` on the same data
    verify(plane.ca, learner)
    assert plane.identity("gateway", "gateway").cert.read_bytes() == kept  # what was fine is kept
