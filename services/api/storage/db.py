"""The registry's database: its engine (SQLite file or PostgreSQL server), transactions and locks.

SQLite: WAL with synchronous=FULL fsyncs each commit before the request returns, so an
acknowledged upload survives a SIGKILL or a power cut; every write transaction is BEGIN
IMMEDIATE, so writers queue for the file's one write lock (busy timeout) instead of failing
when a read turns into a write. PostgreSQL: READ COMMITTED writes, with a row lock or a
transaction-scoped advisory lock (``lock``) where a value is computed from what is stored
(versions, run order), so that several gateways on one server never compute the same one.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import Connection, CursorResult, Engine, create_engine, event, func, select, text
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError

from tendril.errors import InputError

from .migrate import migrate
from .urls import registry_url, shown, sqlite_path

BUSY_TIMEOUT_MS = 10_000
SQLITE_PRAGMAS = ("PRAGMA journal_mode=WAL", "PRAGMA synchronous=FULL", "PRAGMA foreign_keys=ON",
                  f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
WRITE = "tendril_write"  # execution option: this transaction writes (SQLite: BEGIN IMMEDIATE)
QMARK = re.compile(r"'(?:[^']|'')*'|\?|:")  # a quoted literal, a ? parameter, or a colon


class NotFound(LookupError):
    """The thing named does not exist; the message says which."""


class Conflict(Exception):
    """The request contradicts what is stored; the message says how."""


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class Database:
    """One registry database, shared by the request threads through a small pool of connections."""

    def __init__(self, where: str | Path | URL):
        self.url = where if isinstance(where, URL) else registry_url(where)
        self.dialect = self.url.get_backend_name()
        # Several gateways may share a server: what another one may change must be read fresh.
        self.shared = self.dialect != "sqlite"
        try:
            self.engine = _sqlite_engine(self.url) if self.dialect == "sqlite" else _postgres_engine(self.url)
            with self.begin() as conn:
                migrate(conn, shown(self.url))
        except (DBAPIError, OSError) as exc:
            raise InputError(f"cannot open the registry database {shown(self.url)}: {first_line(exc)}") from None

    @contextmanager
    def begin(self) -> Iterator[Connection]:
        """A write transaction: committed when the block ends, rolled back if it raises."""
        with self.engine.connect() as conn:
            conn.execution_options(**{WRITE: True})
            with conn.begin():
                yield conn

    @contextmanager
    def snapshot(self) -> Iterator[Connection]:
        """Several reads that no write can come between."""
        with self.engine.connect() as conn:
            if self.dialect == "postgresql":
                conn.execution_options(isolation_level="REPEATABLE READ", postgresql_readonly=True)
            with conn.begin():
                yield conn

    def fetch(self, statement) -> list:
        with self.snapshot() as conn:
            return list(conn.execute(statement))

    def lock(self, conn: Connection, key: str) -> None:
        """Hold ``key`` until the transaction ends: writers of one key queue, others go on.

        SQLite needs nothing: BEGIN IMMEDIATE already gives each write transaction the whole file.
        """
        if self.dialect == "postgresql":
            number = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big", signed=True)
            conn.execute(select(func.pg_advisory_xact_lock(number)))

    # Raw SQL in sqlite3's style (? parameters), on either backend: for tests and diagnostics, not the stores.
    def read(self, sql: str, params: tuple = ()) -> list[tuple]:
        with self.snapshot() as conn:
            return [tuple(row) for row in conn.execute(*qmark(sql, params))]

    @contextmanager
    def transaction(self) -> Iterator[RawSql]:
        with self.begin() as conn:
            yield RawSql(conn)

    def close(self) -> None:
        self.engine.dispose()


class RawSql:
    def __init__(self, conn: Connection):
        self._conn = conn

    def execute(self, sql: str, params: tuple = ()) -> CursorResult:
        return self._conn.execute(*qmark(sql, params))


def qmark(sql: str, params: tuple) -> tuple:
    """sqlite3's ``?`` parameters as SQLAlchemy's named ones (colons outside them escaped)."""
    names = iter(range(len(params)))

    def rewrite(match: re.Match) -> str:
        token = match.group(0)
        if token == "?":
            return f":p{next(names)}"
        return token.replace(":", "\\:")

    return text(QMARK.sub(rewrite, sql)), {f"p{i}": value for i, value in enumerate(params)}


def first_line(exc: BaseException) -> str:
    cause = getattr(exc, "orig", None) or exc
    return (str(cause).strip().splitlines() or [type(cause).__name__])[0]


def _sqlite_engine(url: URL) -> Engine:
    path = sqlite_path(url)
    path.parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000})

    @event.listens_for(engine, "connect")
    def configure(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None  # no implicit BEGIN: "begin" below says which kind
        cursor = dbapi_connection.cursor()
        for pragma in SQLITE_PRAGMAS:
            cursor.execute(pragma)
        cursor.close()

    @event.listens_for(engine, "begin")
    def begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(WRITE) else "BEGIN")

    return engine


def _postgres_engine(url: URL) -> Engine:
    # pre-ping: a server restart or a failover drops pooled connections; the next request reconnects
    return create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=10,
                         connect_args={"connect_timeout": 10, "application_name": "tendril-gateway"})
