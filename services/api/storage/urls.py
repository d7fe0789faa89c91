"""Where the registry lives, as TENDRIL_DB says it: a file path, ``sqlite:///PATH`` or ``postgresql://...``.

Every URL shown to a person goes through ``shown``, which masks the password.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

from tendril.errors import InputError

SQLITE_DRIVERS = ("sqlite", "sqlite+pysqlite")
# psycopg 3 is the one PostgreSQL driver installed; the others would fail at connect, so they fail here
POSTGRES_DRIVERS = ("postgresql", "postgres", "postgresql+psycopg")
ACCEPTED = "a file path, sqlite:///PATH or postgresql://USER:PASSWORD@HOST:PORT/DATABASE"


def registry_url(where: str | Path) -> URL:
    """The SQLAlchemy URL of a registry: a bare path is a SQLite file (the embedded default)."""
    text = str(where).strip()
    if not text:
        raise InputError(f"the registry location is empty; give {ACCEPTED}")
    if "://" not in text:
        return URL.create("sqlite", database=text)
    scheme = text.split("://", 1)[0]
    try:
        url = make_url(text)
    except ArgumentError:
        raise InputError(f"cannot read the registry URL {scheme}://...; give {ACCEPTED}") from None
    if url.drivername in SQLITE_DRIVERS:
        if not url.database or url.database == ":memory:" or url.host:
            raise InputError(f"the registry URL {shown(url)} names no file; give sqlite:///PATH "
                             "(four slashes for an absolute path)")
        return url.set(drivername="sqlite")
    if url.drivername in POSTGRES_DRIVERS:
        if not url.database:
            raise InputError(f"the registry URL {shown(url)} names no database; give {ACCEPTED}")
        return url.set(drivername="postgresql+psycopg")
    raise InputError(f"the registry cannot be on {url.drivername}:// ({shown(url)}); give {ACCEPTED}")


def shown(url: URL) -> str:
    """The URL as logs and errors may print it: the password masked."""
    return url.render_as_string(hide_password=True)


def sqlite_path(url: URL) -> Path | None:
    """The file of a SQLite registry, None for a server."""
    return Path(url.database) if url.get_backend_name() == "sqlite" else None
