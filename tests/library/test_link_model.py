"""The link's fields are listed once, on LinkSettings: the change message, the process settings and
the `tendril sim` flags are made from them, so a new impairment is one field there."""

import os

import pytest
import typer.main
from pydantic import Field, ValidationError, create_model
from pydantic_settings import BaseSettings, SettingsConfigDict
from typer.testing import CliRunner

from tendril.cli import app
from tendril.errors import InputError
from tendril.link import (LINK_PROFILES, PROFILE_OPTION, LinkChange, LinkSettings, change_model, impairments,
                          option_fields)
from tendril.robot_sim.cli import link_flags
from tendril.settings import Settings, load_settings
from tendril.wire import RobotInfo, _Message, parse_link_change


def option_name(field: str) -> str:
    """A LinkSettings field's name among the options: the profile is link_profile, the rest keep theirs."""
    return PROFILE_OPTION if field == "profile" else field


def flag(field: str) -> str:
    return "--" + option_name(field).replace("_", "-")


def sim_flags() -> dict[str, object]:
    command = typer.main.get_command(app).commands["sim"]
    return {opt: param for param in command.params for opt in param.opts}


class CorruptingLink(LinkSettings):
    """LinkSettings with one more impairment."""

    corrupt: float = Field(0.0, ge=0.0, le=1.0, description="probability that a message is garbled")


def test_the_impairments_are_the_fields_but_profile():
    assert impairments() == ("delay_ms", "jitter_ms", "loss", "duplicate", "reorder")
    assert impairments(CorruptingLink) == (*impairments(), "corrupt")


@pytest.mark.parametrize("field", list(LinkSettings.model_fields))
def test_every_link_field_is_in_the_change_the_settings_and_the_flags(field, monkeypatch):
    info = LinkSettings.model_fields[field]
    # the change message: the field, optional
    assert LinkChange.model_fields[field].default is None
    assert LinkChange(**{field: LINK_PROFILES["gateway"].model_dump()[field]}).model_dump(exclude_none=True)
    # the process settings: its environment variable
    name = option_name(field)
    assert name in Settings.model_fields
    value = "lan" if field == "profile" else "0.25"
    for key in [k for k in os.environ if k.startswith("TENDRIL_")]:
        monkeypatch.delenv(key)
    monkeypatch.setenv(f"TENDRIL_{name.upper()}", value)
    linked = load_settings().link()
    assert getattr(linked, field) == (LINK_PROFILES["lan"].profile if field == "profile" else 0.25)
    # the flag of `tendril sim`, with the field's description as help
    param = sim_flags()[flag(field)]
    assert param.name == name and param.default is None
    if field != "profile":
        assert param.help == info.description


def test_the_contract_keeps_its_names():
    # the JSON of a change and of robot info, the variables and the flags are what they always were
    assert list(LinkChange.model_fields) == ["profile", "delay_ms", "jitter_ms", "loss", "duplicate", "reorder"]
    assert list(RobotInfo.model_fields["link"].annotation.model_fields) == list(LinkChange.model_fields)
    link_options = [f for f in Settings.model_fields if f in option_fields()]
    assert link_options == ["link_profile", "delay_ms", "jitter_ms", "loss", "duplicate", "reorder"]
    assert [o for o in sim_flags() if o in map(flag, LinkSettings.model_fields)] == [
        "--link-profile", "--delay-ms", "--jitter-ms", "--loss", "--duplicate", "--reorder"]
    assert sim_flags()["--link-profile"].help == "one of none, lan, gateway, gateway-fast; default none"


def test_the_link_messages_are_as_strict_as_the_wire():
    strict = {key: _Message.model_config[key] for key in ("extra", "frozen", "allow_inf_nan")}
    for model in (LinkSettings, LinkChange):
        assert {key: model.model_config[key] for key in strict} == strict
    with pytest.raises(ValidationError, match="corrupt"):
        LinkChange(corrupt=0.5)
    with pytest.raises(InputError, match="more than the 4096 allowed"):
        parse_link_change(b'{"loss": 0.1' + b" " * 5000 + b"}")
    # a change is checked against the settings when applied, not when read
    with pytest.raises(InputError, match="bad link settings: loss"):
        LinkChange(loss=2.0).apply(LINK_PROFILES["none"])


def test_a_new_impairment_reaches_the_change_message():
    change = change_model(CorruptingLink)
    assert change is change_model(CorruptingLink) and change.__name__ == "CorruptingLinkChange"
    assert change.model_fields["corrupt"].default is None
    current = CorruptingLink(delay_ms=5.0)
    assert current.is_perfect is False and CorruptingLink(corrupt=0.1).is_perfect is False
    assert CorruptingLink().is_perfect
    changed = change(corrupt=0.1).apply(current)
    assert (type(changed), changed.delay_ms, changed.corrupt) == (CorruptingLink, 5.0, 0.1)
    from_profile = change.model_validate_json(b'{"profile": "gateway", "corrupt": 0.2}').apply(current)
    assert (from_profile.profile, from_profile.delay_ms, from_profile.corrupt) == ("gateway", 1300.0, 0.2)
    with pytest.raises(InputError, match="corrupt"):
        change(corrupt=3.0).apply(current)


def test_a_new_impairment_reaches_the_settings(monkeypatch):
    options = create_model("CorruptingOptions", **option_fields(CorruptingLink))

    class CorruptingSettings(BaseSettings, options):
        model_config = SettingsConfigDict(env_prefix="TENDRIL_", env_ignore_empty=True)

    monkeypatch.setenv("TENDRIL_LINK_PROFILE", "lan")
    monkeypatch.setenv("TENDRIL_CORRUPT", "0.3")
    settings = CorruptingSettings()
    assert (settings.link_profile, settings.corrupt, settings.delay_ms) == ("lan", 0.3, None)


def test_a_new_impairment_reaches_the_flags():
    seen = {}
    cli = typer.Typer(add_completion=False)

    @cli.command()
    @link_flags(CorruptingLink)
    def serve(link_options: dict | None = None, seed: int | None = None) -> None:
        seen.update(link_options, seed=seed)

    command = typer.main.get_command(cli)
    assert [p.opts[0] for p in command.params] == [
        "--link-profile", "--delay-ms", "--jitter-ms", "--loss", "--duplicate", "--reorder", "--corrupt", "--seed"]
    assert next(p for p in command.params if p.name == "corrupt").help == "probability that a message is garbled"
    done = CliRunner().invoke(cli, ["--corrupt", "0.5", "--link-profile", "lan", "--seed", "3"])
    assert done.exit_code == 0, done.output
    assert seen == {"link_profile": "lan", "delay_ms": None, "jitter_ms": None, "loss": None, "duplicate": None,
                    "reorder": None, "corrupt": 0.5, "seed": 3}
