"""The wire contract without a network: keys, messages, link settings, process settings."""

import json

import pytest
from pydantic import ValidationError

from tendril.errors import InputError
from tendril.link import LINK_PROFILES, LinkChange, LinkSettings, link_settings
from tendril.settings import load_settings
from tendril.wire import (
    Command,
    ErrorReply,
    ReplyMeta,
    parse_link_change,
    parse_state_message,
    robot_keys,
)
from tendril.zenoh_config import check_endpoint, zenoh_config


def test_keys_of_a_robot():
    keys = robot_keys("tendril-1")
    assert (keys.cmd, keys.camera, keys.state, keys.info, keys.link) == (
        "tendril/tendril-1/cmd",
        "tendril/tendril-1/camera",
        "tendril/tendril-1/state",
        "tendril/tendril-1/info",
        "tendril/tendril-1/link",
    )


@pytest.mark.parametrize("robot", ["", "a/b", "*", "**", "a$b", "r?x", "-lead", "x" * 65])
def test_robot_ids_that_would_break_a_key_are_refused(robot):
    with pytest.raises(InputError, match="robot id"):
        robot_keys(robot)


def test_command_json_carries_only_the_field_of_its_op():
    assert json.loads(Command(run="r", seq=3, op="step", action=2).to_json()) == {
        "run": "r",
        "seq": 3,
        "op": "step",
        "action": 2,
    }
    assert json.loads(Command(run="r", seq=4, op="goto", state=9).to_json())["state"] == 9


@pytest.mark.parametrize(
    "data",
    [
        {"run": "r", "seq": 0, "op": "step"},  # no action
        {"run": "r", "seq": 0, "op": "reset", "action": 1},  # reset takes a state
        {"run": "r", "seq": 0, "op": "step", "action": 1, "state": 2},
        {"run": "r", "seq": "0", "op": "step", "action": 1},  # strings are not numbers
        {"run": "r", "seq": True, "op": "step", "action": 1},  # nor are booleans
        {"run": "r", "seq": 1.5, "op": "step", "action": 1},
        {"run": "r", "seq": -1, "op": "step", "action": 1},
        {"run": "", "seq": 0, "op": "step", "action": 1},
        {"run": "r", "seq": 0, "op": "jump", "action": 1},
        {"run": "r", "seq": 0, "op": "step", "action": 1, "speed": 2},  # unknown fields are typos
    ],
)
def test_malformed_commands_are_refused(data):
    with pytest.raises(ValidationError):
        Command.model_validate(data)


def test_state_messages_are_told_apart_by_the_error_field():
    meta = ReplyMeta(run="r", seq=1, state=4, valid=False, reason="limit", stamp=1.5)
    assert json.loads(meta.to_json())["reason"] == "limit"
    assert parse_state_message(meta.to_json()) == meta
    ok = ReplyMeta(run="r", seq=2, state=4, valid=True, reason=None, stamp=1.5)
    assert json.loads(ok.to_json())["reason"] is None  # present, as null
    error = ErrorReply(run=None, seq=None, state=4, error="command is not JSON", stamp=2.0)
    assert parse_state_message(error.to_json()) == error
    with pytest.raises(ValidationError):
        ReplyMeta(run="r", seq=1, state=4, valid=True, reason="limit", stamp=0.0)


def test_profiles_and_overrides():
    assert LINK_PROFILES["none"].is_perfect
    assert LINK_PROFILES["gateway"].delay_ms == 1300.0
    fast = link_settings("gateway-fast", loss=0.2)
    assert (fast.profile, fast.delay_ms, fast.loss) == ("gateway-fast", 40.0, 0.2)


@pytest.mark.parametrize(
    ("profile", "overrides", "message"),
    [
        ("mars", {}, "unknown link profile 'mars'"),
        ("lan", {"loss": 1.5}, "loss"),
        ("lan", {"delay_ms": -1.0}, "delay_ms"),
        ("lan", {"jitter_ms": float("nan")}, "jitter_ms"),
    ],
)
def test_bad_link_settings_are_named(profile, overrides, message):
    with pytest.raises(InputError, match=message):
        link_settings(profile, **overrides)


def test_a_link_change_patches_the_current_settings_or_starts_from_a_profile():
    current = LinkSettings(profile="lan", delay_ms=5.0, loss=0.1)
    assert parse_link_change(b'{"jitter_ms": 2}').apply(current) == current.model_copy(update={"jitter_ms": 2.0})
    assert LinkChange(profile="none").apply(current) == LINK_PROFILES["none"]
    for bad in (b"not json", b'{"loss": "much"}', b'{"latency": 3}'):
        with pytest.raises(InputError, match="bad link change"):
            parse_link_change(bad)


def test_settings_from_environment_and_flags(monkeypatch):
    monkeypatch.setenv("TENDRIL_ROBOTS", "arm-a, arm-b")
    monkeypatch.setenv("TENDRIL_LINK_PROFILE", "gateway")
    monkeypatch.setenv("TENDRIL_LOSS", "0.05")
    settings = load_settings()
    assert settings.robots == ["arm-a", "arm-b"]
    assert (settings.link().delay_ms, settings.link().loss) == (1300.0, 0.05)
    flagged = load_settings(link_profile="lan", delay_ms=3.0, robots=["solo"])
    assert (flagged.link().profile, flagged.link().delay_ms, flagged.link().loss) == ("lan", 3.0, 0.05)
    assert flagged.robots == ["solo"]


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"TENDRIL_LINK_PROFILE": "mars"}, "unknown link profile"),
        ({"TENDRIL_DUPLICATE": "2"}, "duplicate"),
        ({"TENDRIL_ROBOTS": "a,a"}, "distinct"),
        ({"TENDRIL_ROBOTS": "a/b"}, "robot id"),
        ({"TENDRIL_SEED": "lucky"}, "seed"),
    ],
)
def test_bad_settings_are_input_errors(monkeypatch, env, message):
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    with pytest.raises(InputError, match=message):
        load_settings()


def test_zenoh_config_turns_multicast_off_and_checks_endpoints():
    config = zenoh_config("client", connect=["tcp/127.0.0.1:7447"], connect_timeout_s=2.5)
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("connect/timeout_ms")) == 2500
    assert json.loads(config.get_json("mode")) == "client"
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "tcp/:7447"):
        with pytest.raises(InputError, match="endpoint"):
            check_endpoint(bad)
    with pytest.raises(InputError, match="mode"):
        zenoh_config("server")
