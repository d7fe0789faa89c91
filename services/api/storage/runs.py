"""Training runs: queued, handed to a learner, their progress, and how they ended."""

from __future__ import annotations

import sqlite3
import uuid
from dataclasses import dataclass

from tendril.api.schemas import RunRequest, RunSpec

from .db import Conflict, Database, NotFound, now

MAX_ERROR_CHARS = 4000
ACTIVE = ("queued", "running")
RUN_COLUMNS = "id, status, request, iteration, total, policy_id, error, created_at, started_at, finished_at, learner"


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


class RunStore:
    """Runs handed to a learner. The dispatcher reports through report_progress and finish.

    The runs table only; the policies table is read, never written, when ``finish`` links a policy.
    """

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
