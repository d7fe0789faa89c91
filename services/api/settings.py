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

from .storage.urls import registry_url, sqlite_path

MIB = 1024 * 1024


class ApiSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TENDRIL_", frozen=True)

    api_token: SecretStr | None = Field(None, description="bearer token every write needs")
    api_upload_token: SecretStr | None = Field(None, description="a second bearer token that may only upload "
                                                                 "policies (POST /policies): the learners'")
    api_read_token_required: bool = Field(False, description="reads need the token too")
    api_insecure: bool = Field(False, description="allow writes without a token when none is set (local use only)")
    # repr=False: a PostgreSQL URL may carry a password
    db: str = Field("tendril-registry.db", repr=False,
                    description="the registry: a SQLite file path, sqlite:///PATH or postgresql://USER:PASS@HOST/DB")
    database_url: str | None = Field(None, repr=False, description="the same as db, which it wins over")
    api_host: str = "127.0.0.1"
    api_port: int = Field(8000, ge=1, le=65535)
    api_run_stale_s: float = Field(60.0, gt=0, le=86400, description="a running run its learner says nothing "
                                                                     "of for this long is marked stale")
    api_max_body_bytes: int = Field(16 * MIB, ge=1024, le=1024 * MIB)  # a checkpoint's MAX_CHECKPOINT_BYTES fits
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

    @field_validator("db", "database_url", mode="before")
    @classmethod
    def _path_as_text(cls, where: object) -> object:
        return str(where) if isinstance(where, Path) else where

    @field_validator("db", "database_url")
    @classmethod
    def _a_registry_url(cls, where: str | None) -> str | None:
        if where is not None:
            try:
                registry_url(where)
            except InputError as exc:
                raise ValueError(str(exc)) from None
        return where

    def registry_url(self):
        """The registry's SQLAlchemy URL (sqlalchemy.engine.URL; print it with storage.urls.shown)."""
        return registry_url(str(self.database_url if self.database_url is not None else self.db))

    def db_path(self) -> Path | str:
        """The registry's SQLite file, or for a server its URL as given (open_registry takes either)."""
        url = self.registry_url()
        path = sqlite_path(url)
        return path if path is not None else str(self.database_url if self.database_url is not None else self.db)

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
