"""The registry's SQLite file: its connection, schema, migrations and transactions.

One connection, shared by all request threads behind a lock: SQLite
serialises writers anyway, and reads of the hot path are served from memory
(policy versions are immutable, so their bytes can be cached forever).
WAL with synchronous=FULL fsyncs each commit before the request returns, so
an acknowledged upload survives a SIGKILL or a power cut.

The tables are linked by foreign keys only: no trigger, and no store writes
another's table (a run gets its policy through ``RunStore.finish`` alone).
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from tendril.errors import InputError

SCHEMA_VERSION = 3
# A run's mean theta as its learner reported it, at most MAX_THETA_POINTS rows a run (runs.py thins them).
RUN_THETA_TABLE = """
CREATE TABLE IF NOT EXISTS run_theta (
    run_id TEXT NOT NULL REFERENCES runs (id),
    iteration INTEGER NOT NULL,
    theta1 REAL NOT NULL,
    theta2 REAL NOT NULL,
    theta3 REAL NOT NULL,
    PRIMARY KEY (run_id, iteration)
) WITHOUT ROWID;
"""
SCHEMA = """
CREATE TABLE policies (
    id INTEGER PRIMARY KEY,
    scenario TEXT NOT NULL,
    robot TEXT NOT NULL,
    version INTEGER NOT NULL,
    checksum TEXT NOT NULL UNIQUE,
    run_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    body BLOB NOT NULL,
    UNIQUE (scenario, robot, version)
);
CREATE INDEX policies_by_scenario ON policies (scenario, id);
CREATE TABLE policy_robots (
    robot TEXT NOT NULL,
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    PRIMARY KEY (robot, policy_id)
) WITHOUT ROWID;
CREATE TABLE tags (
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    tag TEXT NOT NULL,
    PRIMARY KEY (policy_id, tag)
) WITHOUT ROWID;
CREATE INDEX tags_by_tag ON tags (tag);
CREATE TABLE aliases (
    scenario TEXT NOT NULL,
    alias TEXT NOT NULL,
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    updated_at TEXT NOT NULL,
    PRIMARY KEY (scenario, alias)
) WITHOUT ROWID;
CREATE TABLE runs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    scenario TEXT NOT NULL,
    request TEXT NOT NULL,
    iteration INTEGER NOT NULL,
    total INTEGER NOT NULL,
    policy_id INTEGER REFERENCES policies (id),
    error TEXT,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    learner TEXT
);
""" + RUN_THETA_TABLE
# Each step from the schema version before it; version 2 records the learner that took each run, version 3
# the mean theta its learner reported as it trained (IF NOT EXISTS: a file whose version was set back by
# hand may have the table already, and must still open).
MIGRATIONS = {1: "ALTER TABLE runs ADD COLUMN learner TEXT;", 2: RUN_THETA_TABLE}


class NotFound(LookupError):
    """The thing named does not exist; the message says which."""


class Conflict(Exception):
    """The request contradicts what is stored; the message says how."""


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class Database:
    def __init__(self, path: Path):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=FULL")
            self._conn.execute("PRAGMA foreign_keys=ON")
            self._conn.execute("PRAGMA busy_timeout=10000")
            self._migrate(path)
        except (sqlite3.DatabaseError, OSError) as exc:
            raise InputError(f"cannot open the registry database {path}: {exc}") from None
        self._lock = threading.Lock()

    def _migrate(self, path: Path) -> None:
        version = self._conn.execute("PRAGMA user_version").fetchone()[0]
        if version == 0:
            self._conn.executescript(f"BEGIN; {SCHEMA} PRAGMA user_version={SCHEMA_VERSION}; COMMIT;")
        elif version in MIGRATIONS:  # an older registry: upgraded in place, in one transaction
            steps = " ".join(MIGRATIONS[v] for v in range(version, SCHEMA_VERSION))
            self._conn.executescript(f"BEGIN; {steps} PRAGMA user_version={SCHEMA_VERSION}; COMMIT;")
        elif version != SCHEMA_VERSION:
            raise InputError(f"{path} has registry schema {version}; this gateway reads schema {SCHEMA_VERSION}")

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    def read(self, sql: str, params: tuple = ()) -> list[tuple]:
        with self._lock:
            return self._conn.execute(sql, params).fetchall()

    @contextmanager
    def snapshot(self) -> Iterator[sqlite3.Connection]:
        """Several reads that no write can come between."""
        with self._lock:
            yield self._conn

    def close(self) -> None:
        with self._lock:
            self._conn.close()
