"""Process settings from the environment (prefix ``TENDRIL_``) and command-line flags.

Flags are passed to ``load_settings`` and win over the environment, which wins
over the defaults. Link fields left unset take the value of the chosen link
profile: ``TENDRIL_LINK_PROFILE=gateway TENDRIL_LOSS=0.05`` is the gateway
profile with 5 % loss.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from .errors import InputError
from .wire import DEFAULT_ROBOT_ID, DEFAULT_ROUTER_ENDPOINT, LinkSettings, check_robot_id, link_settings


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TENDRIL_", frozen=True)

    # robots served by one `tendril sim` process; env: comma-separated ids
    robots: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROBOT_ID], min_length=1)
    # where clients connect to and the router listens on
    router_endpoint: str = DEFAULT_ROUTER_ENDPOINT
    # how long a client waits for the router when it starts first
    connect_timeout_s: float = Field(10.0, ge=0.0, le=3600.0)
    scenario: str = "planar"
    seed: int | None = None

    # the learner: where it keeps checkpoints, and the gateway it uploads policies to
    runs_dir: str = ".tendril/runs"
    api_url: str | None = None
    api_token: str | None = None

    link_profile: str = "none"
    delay_ms: float | None = None
    jitter_ms: float | None = None
    loss: float | None = None
    duplicate: float | None = None
    reorder: float | None = None

    @field_validator("robots", mode="before")
    @classmethod
    def _split_ids(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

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
        return link_settings(
            self.link_profile,
            delay_ms=self.delay_ms,
            jitter_ms=self.jitter_ms,
            loss=self.loss,
            duplicate=self.duplicate,
            reorder=self.reorder,
        )


def load_settings(**flags: Any) -> Settings:
    """Settings from the environment, with the flags that were given (not None) on top."""
    try:
        return Settings(**{name: value for name, value in flags.items() if value is not None})
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"])
            message = err["msg"].removeprefix("Value error, ")
            lines.append(f"  - {where}: {message}" if where else f"  - {message}")
        raise InputError("bad settings (flags or TENDRIL_* environment):\n" + "\n".join(lines)) from None
