"""Process settings from the environment (prefix ``TENDRIL_``) and command-line flags.

Flags are passed to ``load_settings`` and win over the environment, which wins
over the defaults. Link fields left unset take the value of the chosen link
profile: ``TENDRIL_LINK_PROFILE=gateway TENDRIL_LOSS=0.05`` is the gateway
profile with 5 % loss.

A robot id of ``@hostname`` (``TENDRIL_ROBOTS=@hostname`` or ``--robot
@hostname``) stands for this host's name, made into a valid robot id: every
container gets a distinct id without being told one, so ``docker compose up
--scale robot_sim=4`` gives four robots (docs/deploy.md).
"""

from __future__ import annotations

import re
import socket
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError, create_model, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from .errors import InputError, problem_lines
from .link import LinkSettings, impairments, link_settings, option_fields
from .wire import DEFAULT_ROBOT_ID, check_robot_id

HOSTNAME_ROBOT_ID = "@hostname"
# a robot id is at most 64 characters (wire.ROBOT_ID_PATTERN)
_MAX_ROBOT_ID = 64


def hostname_robot_id(hostname: str | None = None) -> str:
    """The host's name (``socket.gethostname()`` unless given) as a robot id.

    Characters a robot id cannot hold become '-', leading ones that cannot start
    it are dropped and the rest is cut at 64 characters, so a container's name
    (Docker uses the container id) or ``host.example.org`` still makes one chunk
    of a key expression. Ids are only as distinct as the host names: Docker gives
    every container its own, two hosts that share a name share an id.
    """
    name = socket.gethostname() if hostname is None else hostname
    robot = re.sub(r"[^A-Za-z0-9_.-]", "-", name)
    robot = re.sub(r"^[^A-Za-z0-9]+", "", robot)[:_MAX_ROBOT_ID]
    if not robot:
        raise InputError(f"host name {name!r} has no letter or digit to make a robot id of; give --robot ID")
    return check_robot_id(robot)


# The link's settings, made from LinkSettings' fields: TENDRIL_LINK_PROFILE and one
# variable per impairment (TENDRIL_DELAY_MS, TENDRIL_LOSS, ...), unset: the profile's.
_LinkOptions = create_model("_LinkOptions", **option_fields(LinkSettings))


class Settings(BaseSettings, _LinkOptions):
    # An empty variable is an unset one: `TENDRIL_LOSS=` (as docker compose passes
    # `${TENDRIL_LOSS:-}`) leaves the field to its default or the link profile.
    model_config = SettingsConfigDict(env_prefix="TENDRIL_", frozen=True, env_ignore_empty=True)

    # robots served by one `tendril sim` process; env: comma-separated ids, "@hostname" for this host's name
    robots: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROBOT_ID], min_length=1)
    # where clients connect to and the router listens on; unset: the --zenoh-config file's
    # endpoints, else tcp/127.0.0.1:7447
    router_endpoint: str | None = None
    # a Zenoh JSON5 file merged over the project's defaults (TLS, access control, ...; docs/security.md)
    zenoh_config: Path | None = None
    # how long a client waits for the router when it starts first
    connect_timeout_s: float = Field(10.0, ge=0.0, le=3600.0)
    scenario: str = "planar"
    seed: int | None = None

    # the learner: its id (for its health check), where it keeps checkpoints, and the
    # gateway it uploads policies to
    learner_id: str = HOSTNAME_ROBOT_ID
    runs_dir: str = ".tendril/runs"
    api_url: str | None = None
    api_token: str | None = None

    # and the link's: link_profile and each impairment of LinkSettings (_LinkOptions)

    @property
    def connect_endpoints(self) -> list[str]:
        """The endpoint given explicitly (flag or TENDRIL_ROUTER_ENDPOINT), or none: the file's or the default."""
        return [self.router_endpoint] if self.router_endpoint else []

    @field_validator("robots", mode="before")
    @classmethod
    def _split_ids(cls, value: Any) -> Any:
        if isinstance(value, str):
            value = [part.strip() for part in value.split(",") if part.strip()]
        if isinstance(value, list | tuple):
            try:
                return [hostname_robot_id() if robot == HOSTNAME_ROBOT_ID else robot for robot in value]
            except InputError as exc:
                raise ValueError(str(exc)) from None
        return value

    @field_validator("learner_id")
    @classmethod
    def _learner_id(cls, value: str) -> str:
        try:
            return check_robot_id(hostname_robot_id() if value == HOSTNAME_ROBOT_ID else value)
        except InputError as exc:
            raise ValueError(str(exc)) from None

    @field_validator("robots")
    @classmethod
    def _valid_ids(cls, ids: list[str]) -> list[str]:
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be distinct, got {ids}")
        try:
            return [check_robot_id(robot) for robot in ids]
        except InputError as exc:
            raise ValueError(str(exc)) from None

    @model_validator(mode="after")
    def _valid_link(self) -> Settings:
        try:
            self.link()
        except InputError as exc:
            raise ValueError(str(exc)) from None
        return self

    def link(self) -> LinkSettings:
        """The link profile with the fields given explicitly (flags or environment) overriding it."""
        return link_settings(self.link_profile, **{name: getattr(self, name) for name in impairments()})


def load_settings(**flags: Any) -> Settings:
    """Settings from the environment, with the flags that were given (not None) on top."""
    try:
        return Settings(**{name: value for name, value in flags.items() if value is not None})
    except ValidationError as exc:
        raise InputError("bad settings (flags or TENDRIL_* environment):"
                         + problem_lines(exc, default_where=None)) from None
