"""The registry's SQLite file. Every SQL statement of the API lives in this module.

One connection, shared by all request threads behind a lock: SQLite
serialises writers anyway, and reads of the hot path are served from memory
(policy versions are immutable, so their bytes can be cached forever).
WAL with synchronous=FULL fsyncs each commit before the request returns, so
an acknowledged upload survives a SIGKILL or a power cut.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
import uuid
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

from tendril.errors import InputError
from tendril.policy_file import PolicyFile

from .schemas import RESERVED_ALIASES, RunRequest, RunSpec

SCHEMA_VERSION = 2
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
"""
# Each step from the schema version before it; version 2 records the learner that took each run.
MIGRATIONS = {1: "ALTER TABLE runs ADD COLUMN learner TEXT;"}
BODY_CACHE_BYTES = 256 * 1024 * 1024
MAX_ERROR_CHARS = 4000
ACTIVE = ("queued", "running")


class NotFound(LookupError):
    """The thing named does not exist; the message says which."""


class Conflict(Exception):
    """The request contradicts what is stored; the message says how."""


@dataclass(frozen=True)
class PolicyMeta:
    id: int
    scenario: str
    robot: str
    version: int
    checksum: str
    run_id: str
    created_at: str


@dataclass(frozen=True)
class Labels:
    tags: list[str]
    aliases: list[str]


@dataclass(frozen=True)
class StoredRun:
    id: str
    status: str
    request: RunSpec
    iteration: int
    total: int
    policy_id: int | None
    error: str | None
    created_at: str
    started_at: str | None
    finished_at: str | None
    learner: str | None  # the learner that acknowledged the run; only its reports count


def canonical_json(policy: PolicyFile) -> bytes:
    """The stored form of a policy: sorted keys, no spaces, defaults filled in.

    Two uploads that mean the same policy give the same bytes, hence the same
    checksum, whatever key order or whitespace the client used.
    """
    return json.dumps(policy.model_dump(mode="json"), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False).encode()


def checksum_of(body: bytes) -> str:
    return "sha256:" + hashlib.sha256(body).hexdigest()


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


@dataclass(frozen=True)
class StoredPolicy:
    meta: PolicyMeta
    body: bytes  # the canonical JSON; its sha256 is meta.checksum


class PolicyCache:
    """Least-recently-used stored policies, bounded by the total size of their bodies."""

    def __init__(self, budget: int):
        self._items: OrderedDict[int, StoredPolicy] = OrderedDict()
        self._budget, self._size = budget, 0
        self._lock = threading.Lock()

    def get(self, policy_id: int) -> StoredPolicy | None:
        with self._lock:
            found = self._items.get(policy_id)
            if found is not None:
                self._items.move_to_end(policy_id)
            return found

    def put(self, stored: StoredPolicy) -> None:
        with self._lock:
            if stored.meta.id in self._items:
                return
            self._items[stored.meta.id] = stored
            self._size += len(stored.body)
            while self._size > self._budget and len(self._items) > 1:
                self._size -= len(self._items.popitem(last=False)[1].body)


META_COLUMNS = "p.id, p.scenario, p.robot, p.version, p.checksum, p.run_id, p.created_at"


class PolicyStore:
    def __init__(self, db: Database, cache_bytes: int = BODY_CACHE_BYTES):
        self._db = db
        self._policies = PolicyCache(cache_bytes)  # versions are immutable: cached for good
        # Tags and aliases change, but only through this object: every write
        # clears this cache (inside its transaction) instead of every read asking SQLite.
        self._labels: dict[int, Labels] = {}

    def add(self, policy: PolicyFile) -> tuple[PolicyMeta, bool]:
        """Store a new version, or return the stored one with the same checksum (created=False)."""
        body = canonical_json(policy)
        checksum = checksum_of(body)
        robots = sorted(set(policy.provenance.robot))
        robot, scenario, run_id = ",".join(robots), policy.scenario.name, policy.provenance.run_id
        with self._db.transaction() as tx:
            row = tx.execute(f"SELECT {META_COLUMNS} FROM policies p WHERE checksum = ?", (checksum,)).fetchone()
            if row is not None:
                return PolicyMeta(*row), False
            version = tx.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM policies WHERE scenario = ? AND robot = ?",
                                 (scenario, robot)).fetchone()[0]
            meta = PolicyMeta(0, scenario, robot, version, checksum, run_id, now())
            cur = tx.execute("INSERT INTO policies (scenario, robot, version, checksum, run_id, created_at, body) "
                             "VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (scenario, robot, version, checksum, run_id, meta.created_at, body))
            meta = replace(meta, id=cur.lastrowid)
            tx.executemany("INSERT INTO policy_robots (robot, policy_id) VALUES (?, ?)", [(r, meta.id) for r in robots])
            # no run is linked here: a policy naming a run proves nothing; RunStore.finish links it
            self._labels.clear()  # "latest" of this scenario moved
        return meta, True

    def peek(self, policy_id: int) -> StoredPolicy | None:
        """The policy if it is in memory, else None; never touches the database (safe in an event loop)."""
        return self._policies.get(policy_id)

    def peek_labels(self, policy_id: int) -> Labels | None:
        return self._labels.get(policy_id)

    def get(self, policy_id: int) -> StoredPolicy:
        cached = self._policies.get(policy_id)
        if cached is not None:
            return cached
        rows = self._db.read(f"SELECT {META_COLUMNS}, p.body FROM policies p WHERE id = ?", (policy_id,))
        if not rows:
            raise NotFound(f"no policy with id {policy_id}")
        stored = StoredPolicy(PolicyMeta(*rows[0][:-1]), rows[0][-1])
        self._policies.put(stored)
        return stored

    def labels(self, policy_id: int) -> Labels:
        cached = self._labels.get(policy_id)
        if cached is not None:
            return cached
        scenario = self.get(policy_id).meta.scenario
        with self._db.snapshot() as conn:
            tags = [t for (t,) in conn.execute("SELECT tag FROM tags WHERE policy_id = ? ORDER BY tag", (policy_id,))]
            aliases = [a for (a,) in conn.execute("SELECT alias FROM aliases WHERE policy_id = ?", (policy_id,))]
            latest = conn.execute("SELECT MAX(id) FROM policies WHERE scenario = ?", (scenario,)).fetchone()[0]
            labels = Labels(tags, sorted(aliases + (["latest"] if latest == policy_id else [])))
            self._labels[policy_id] = labels
        return labels

    def list(self, scenario: str | None, robot: str | None, tag: str | None,
             limit: int, offset: int) -> list[PolicyMeta]:
        """Newest first."""
        where, params = ["1"], []
        if scenario is not None:
            where.append("p.scenario = ?")
            params.append(scenario)
        if robot is not None:
            where.append("EXISTS (SELECT 1 FROM policy_robots r WHERE r.policy_id = p.id AND r.robot = ?)")
            params.append(robot)
        if tag is not None:
            where.append("EXISTS (SELECT 1 FROM tags t WHERE t.policy_id = p.id AND t.tag = ?)")
            params.append(tag)
        rows = self._db.read(f"SELECT {META_COLUMNS} FROM policies p WHERE {' AND '.join(where)} "
                             "ORDER BY p.id DESC LIMIT ? OFFSET ?", (*params, limit, offset))
        return [PolicyMeta(*row) for row in rows]

    def count(self) -> int:
        return self._db.read("SELECT COUNT(*) FROM policies")[0][0]

    def add_tags(self, policy_id: int, tags: list[str]) -> list[str]:
        self.get(policy_id)
        with self._db.transaction() as tx:
            tx.executemany("INSERT OR IGNORE INTO tags (policy_id, tag) VALUES (?, ?)", [(policy_id, t) for t in tags])
            self._labels.clear()
        return self.labels(policy_id).tags

    def remove_tag(self, policy_id: int, tag: str) -> list[str]:
        self.get(policy_id)
        with self._db.transaction() as tx:
            if tx.execute("DELETE FROM tags WHERE policy_id = ? AND tag = ?", (policy_id, tag)).rowcount == 0:
                raise NotFound(f"policy {policy_id} has no tag {tag!r}")
            self._labels.clear()
        return self.labels(policy_id).tags

    def resolve(self, scenario: str, alias: str) -> int:
        """The policy id an alias of a scenario points to."""
        if alias == "latest":
            found = self._latest_id(scenario)
        else:
            rows = self._db.read("SELECT policy_id FROM aliases WHERE scenario = ? AND alias = ?", (scenario, alias))
            found = rows[0][0] if rows else None
        if found is None:
            raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
        return found

    def aliases(self, scenario: str) -> list[tuple[str, int]]:
        rows = self._db.read("SELECT alias, policy_id FROM aliases WHERE scenario = ?", (scenario,))
        latest = self._latest_id(scenario)
        return sorted(rows + ([("latest", latest)] if latest is not None else []))

    def set_alias(self, scenario: str, alias: str, policy_id: int) -> None:
        self._refuse_reserved(alias)
        target = self.get(policy_id).meta
        if target.scenario != scenario:
            raise Conflict(f"policy {policy_id} belongs to scenario {target.scenario!r}, not {scenario!r}")
        with self._db.transaction() as tx:
            tx.execute("INSERT INTO aliases (scenario, alias, policy_id, updated_at) VALUES (?, ?, ?, ?) "
                       "ON CONFLICT (scenario, alias) DO UPDATE SET policy_id = excluded.policy_id, "
                       "updated_at = excluded.updated_at", (scenario, alias, policy_id, now()))
            self._labels.clear()

    def delete_alias(self, scenario: str, alias: str) -> None:
        self._refuse_reserved(alias)
        with self._db.transaction() as tx:
            if tx.execute("DELETE FROM aliases WHERE scenario = ? AND alias = ?", (scenario, alias)).rowcount == 0:
                raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
            self._labels.clear()

    def _latest_id(self, scenario: str) -> int | None:
        return self._db.read("SELECT MAX(id) FROM policies WHERE scenario = ?", (scenario,))[0][0]

    @staticmethod
    def _refuse_reserved(alias: str) -> None:
        if alias in RESERVED_ALIASES:
            raise Conflict(f"alias {alias!r} is kept by the registry (it moves to each new version) and cannot be set")


RUN_COLUMNS = "id, status, request, iteration, total, policy_id, error, created_at, started_at, finished_at, learner"


class RunStore:
    """Runs handed to a learner. The dispatcher reports through report_progress and finish."""

    def __init__(self, db: Database):
        self._db = db

    def create(self, request: RunRequest) -> StoredRun:
        run_id = uuid.uuid4().hex
        with self._db.transaction() as tx:
            tx.execute("INSERT INTO runs (id, status, scenario, request, iteration, total, created_at) "
                       "VALUES (?, 'queued', ?, ?, 0, ?, ?)",
                       (run_id, request.scenario, request.model_dump_json(), request.iterations, now()))
        return self.get(run_id)

    def get(self, run_id: str) -> StoredRun:
        rows = self._db.read(f"SELECT {RUN_COLUMNS} FROM runs WHERE id = ?", (run_id,))
        if not rows:
            raise NotFound(f"no run with id {run_id!r}")
        return _run(rows[0])

    def list(self, status: str | None, scenario: str | None, limit: int, offset: int) -> list[StoredRun]:
        """Newest first."""
        rows = self._db.read(f"SELECT {RUN_COLUMNS} FROM runs WHERE (?1 IS NULL OR status = ?1) "
                             "AND (?2 IS NULL OR scenario = ?2) ORDER BY rowid DESC LIMIT ?3 OFFSET ?4",
                             (status, scenario, limit, offset))
        return [_run(row) for row in rows]

    def assign_learner(self, run_id: str, learner: str) -> bool:
        """Record the learner that acknowledged a queued or running run; False if it has one or has ended."""
        with self._db.transaction() as tx:
            changed = tx.execute("UPDATE runs SET learner = ? WHERE id = ? AND learner IS NULL AND status IN (?, ?)",
                                 (learner, run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def report_progress(self, run_id: str, iteration: int, total: int) -> bool:
        """Iteration ``iteration`` of ``total`` is done; the run is running. False once it has finished."""
        if not 0 <= iteration <= total or total < 1:
            raise ValueError(f"progress {iteration}/{total} needs 0 <= iteration <= total and total >= 1")
        with self._db.transaction() as tx:
            changed = tx.execute(
                "UPDATE runs SET status = 'running', iteration = ?, total = ?, started_at = COALESCE(started_at, ?) "
                "WHERE id = ? AND status IN (?, ?)", (iteration, total, now(), run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def finish(self, run_id: str, policy_id: int | None, error: str | None) -> bool:
        """The run succeeded (error None) or failed. False, and no change, once it has finished already.

        A ``policy_id`` links that policy to the run, which is how a run gets its policy: the
        policy must exist and name this run in its provenance (Conflict otherwise).
        """
        status = "succeeded" if error is None else "failed"
        with self._db.transaction() as tx:
            if policy_id is not None:
                self._check_policy_of_run(tx, run_id, policy_id)
            changed = tx.execute(
                "UPDATE runs SET status = ?, policy_id = COALESCE(?, policy_id), error = ?, finished_at = ?, "
                "iteration = CASE WHEN ? = 'succeeded' THEN total ELSE iteration END "
                "WHERE id = ? AND status IN (?, ?)",
                (status, policy_id, None if error is None else error[:MAX_ERROR_CHARS], now(), status,
                 run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def cancel(self, run_id: str) -> StoredRun:
        with self._db.transaction() as tx:
            changed = tx.execute("UPDATE runs SET status = 'cancelled', finished_at = ? "
                                 "WHERE id = ? AND status IN (?, ?)", (now(), run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        run = self.get(run_id)
        if not changed:
            raise Conflict(f"run {run_id} has already {run.status}; only queued or running runs can be cancelled")
        return run

    @staticmethod
    def _check_policy_of_run(tx: sqlite3.Connection, run_id: str, policy_id: int) -> None:
        row = tx.execute("SELECT run_id FROM policies WHERE id = ?", (policy_id,)).fetchone()
        if row is None:
            raise NotFound(f"no policy with id {policy_id}")
        if row[0] != run_id:
            raise Conflict(f"policy {policy_id} comes from run {row[0]!r}, not from run {run_id!r}")

    @staticmethod
    def _exists(tx: sqlite3.Connection, run_id: str) -> None:
        if tx.execute("SELECT 1 FROM runs WHERE id = ?", (run_id,)).fetchone() is None:
            raise NotFound(f"no run with id {run_id!r}")


def _run(row: tuple) -> StoredRun:
    return StoredRun(row[0], row[1], RunSpec.model_validate_json(row[2]), *row[3:])


@dataclass(frozen=True)
class Registry:
    """Everything the gateway stores, over one database."""

    db: Database
    policies: PolicyStore
    runs: RunStore

    def close(self) -> None:
        self.db.close()


def open_registry(path: Path) -> Registry:
    db = Database(path)
    return Registry(db, PolicyStore(db), RunStore(db))

