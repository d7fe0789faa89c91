"""Settings of the API gateway, from the environment (prefix ``TENDRIL_``) and flags.

See docs/api.md for what each one does. Tokens are SecretStr so they never
show up in a repr, a log line or a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from tendril.errors import InputError, problem_lines

MIB = 1024 * 1024
SQLITE_URL_PREFIX = "sqlite:///"


class ApiSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TENDRIL_", frozen=True)

    api_token: SecretStr | None = Field(None, description="bearer token every write needs")
    api_upload_token: SecretStr | None = Field(None, description="a second bearer token that may only upload "
                                                                 "policies (POST /policies): the learners'")
    api_read_token_required: bool = Field(False, description="reads need the token too")
    api_insecure: bool = Field(False, description="allow writes without a token when none is set (local use only)")
    db: Path = Field(Path("tendril-registry.db"), description="SQLite file of the registry")
    database_url: str | None = Field(None, description="sqlite:///path; wins over db")
    api_host: str = "127.0.0.1"
    api_port: int = Field(8000, ge=1, le=65535)
    api_run_stale_s: float = Field(60.0, gt=0, le=86400, description="a running run its learner says nothing "
                                                                     "of for this long is marked stale")
    api_max_body_bytes: int = Field(8 * MIB, ge=1024, le=1024 * MIB)
    api_body_timeout_s: float = Field(30.0, gt=0, le=3600,
                                      description="longest time to receive a request body; a slower client gets 408")
    api_max_uploads: int = Field(4, ge=1, le=256,
                                 description="POST /policies handled at once; beyond that 503 with Retry-After")
    router_endpoint: str | None = Field(None, description="Zenoh router to hand runs to learners through; "
                                                          "unset: POST /runs fails, nothing to run them")
    zenoh_config: Path | None = Field(None, description="Zenoh JSON5 file merged over the defaults "
                                                        "(TLS, access control; docs/security.md)")

    @field_validator("api_token", "api_upload_token")
    @classmethod
    def _blank_token_is_no_token(cls, token: SecretStr | None) -> SecretStr | None:
        # TENDRIL_API_TOKEN= (empty) must not become a token that an empty header matches
        return token if token is not None and token.get_secret_value().strip() else None

    @field_validator("database_url")
    @classmethod
    def _sqlite_only(cls, url: str | None) -> str | None:
        if url is not None and (not url.startswith(SQLITE_URL_PREFIX) or len(url) == len(SQLITE_URL_PREFIX)):
            raise ValueError(f"only {SQLITE_URL_PREFIX}<path> is supported for now, got {url.split(':', 1)[0]}:...")
        return url

    def db_path(self) -> Path:
        if self.database_url is not None:
            return Path(self.database_url[len(SQLITE_URL_PREFIX):])
        return self.db

    @property
    def writes_open(self) -> bool:
        """Whether writes are possible at all: a token is set, or insecure mode was asked for."""
        return self.api_token is not None or self.api_insecure


def load_api_settings(**flags: Any) -> ApiSettings:
    """Settings from the environment with the flags that were given (not None) on top."""
    try:
        return ApiSettings(**{name: value for name, value in flags.items() if value is not None})
    except ValidationError as exc:
        raise InputError("bad API settings (flags or TENDRIL_* environment):"
                         + problem_lines(exc, name=lambda where: f"TENDRIL_{where.upper()}")) from None
