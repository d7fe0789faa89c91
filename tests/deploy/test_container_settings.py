"""Settings as containers give them: `@hostname` robot ids and empty variables."""

import socket

import pytest

from tendril.errors import InputError
from tendril.settings import hostname_robot_id, load_settings
from tendril.wire import DEFAULT_ROBOT_ID, ROBOT_ID_PATTERN


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch):
    for key in ("TENDRIL_ROBOTS", "TENDRIL_LINK_PROFILE", "TENDRIL_LOSS", "TENDRIL_DELAY_MS"):
        monkeypatch.delenv(key, raising=False)


def on_host(monkeypatch, name):
    monkeypatch.setattr(socket, "gethostname", lambda: name)


@pytest.mark.parametrize(("hostname", "robot"), [
    ("3f2a9c01d4e7", "3f2a9c01d4e7"),  # what Docker names a container's host
    ("arm-lab.example.org", "arm-lab.example.org"),
    ("Robot Host_1", "Robot-Host_1"),  # no spaces in a key expression chunk
    ("_sim#2", "sim-2"),  # may not start with '_'; '#' is a Zenoh wildcard
    ("*/**", None), ("", None),  # nothing to name a robot after
])
def test_a_host_name_becomes_a_robot_id(hostname, robot):
    if robot is None:
        with pytest.raises(InputError, match="host name"):
            hostname_robot_id(hostname)
    else:
        assert hostname_robot_id(hostname) == robot


def test_a_long_host_name_is_cut_to_a_valid_id():
    robot = hostname_robot_id("h" * 40 + "." + "x" * 40)
    assert len(robot) == 64 and ROBOT_ID_PATTERN.fullmatch(robot)


def test_at_hostname_in_the_environment_is_this_hosts_name(monkeypatch):
    on_host(monkeypatch, "7c1e2f3a4b5d")
    monkeypatch.setenv("TENDRIL_ROBOTS", "@hostname")
    assert load_settings().robots == ["7c1e2f3a4b5d"]
    monkeypatch.setenv("TENDRIL_ROBOTS", "@hostname, arm-2")
    assert load_settings().robots == ["7c1e2f3a4b5d", "arm-2"]
    # as a flag too (`tendril sim --robot @hostname`)
    assert load_settings(robots=["@hostname"]).robots == ["7c1e2f3a4b5d"]


def test_replicas_on_distinct_hosts_get_distinct_ids(monkeypatch):
    monkeypatch.setenv("TENDRIL_ROBOTS", "@hostname")
    ids = []
    for container in ("0a1b2c3d4e5f", "1b2c3d4e5f60", "2c3d4e5f6071", "3d4e5f607182"):
        on_host(monkeypatch, container)
        ids.extend(load_settings().robots)
    assert len(set(ids)) == 4


def test_at_hostname_is_checked_like_any_id(monkeypatch):
    on_host(monkeypatch, "arm-2")
    monkeypatch.setenv("TENDRIL_ROBOTS", "@hostname,arm-2")
    with pytest.raises(InputError, match="distinct"):
        load_settings()
    on_host(monkeypatch, "---")
    monkeypatch.setenv("TENDRIL_ROBOTS", "@hostname")
    with pytest.raises(InputError, match="robots: host name '---'"):
        load_settings()
    # only the exact word is special: '@' is no robot id character
    monkeypatch.setenv("TENDRIL_ROBOTS", "@host")
    with pytest.raises(InputError, match="robot id"):
        load_settings()


def test_an_empty_variable_is_an_unset_one(monkeypatch):
    # compose passes `${TENDRIL_LOSS:-}` as an empty variable
    monkeypatch.setenv("TENDRIL_LINK_PROFILE", "gateway")
    monkeypatch.setenv("TENDRIL_LOSS", "")
    monkeypatch.setenv("TENDRIL_DELAY_MS", "")
    monkeypatch.setenv("TENDRIL_ROBOTS", "")
    settings = load_settings()
    assert (settings.link().loss, settings.link().delay_ms) == (0.01, 1300.0)  # the gateway profile's
    assert settings.robots == [DEFAULT_ROBOT_ID]
    monkeypatch.setenv("TENDRIL_LOSS", "0.2")
    assert load_settings().link().loss == 0.2
