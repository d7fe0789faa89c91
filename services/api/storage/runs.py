"""Training runs: queued, handed to a learner, their progress, and how they ended."""

from __future__ import annotations

import math
import sqlite3
import uuid
from dataclasses import dataclass

from tendril.api.schemas import RunRequest, RunSpec

from .db import Conflict, Database, NotFound, now

MAX_ERROR_CHARS = 4000
MAX_THETA_POINTS = 500  # of a run's theta history: a plot's worth, 40 bytes of row each
# Not ended: a run interrupted with its learner, or gone stale without reports, can still resume or be cancelled.
ACTIVE = ("queued", "running", "interrupted", "stale")
IN_ACTIVE = f"status IN ({', '.join('?' * len(ACTIVE))})"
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
            changed = tx.execute("UPDATE runs SET learner = ? WHERE id = ? AND learner IS NULL AND " + IN_ACTIVE,
                                 (learner, run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def report_progress(self, run_id: str, iteration: int, total: int,
                        theta: tuple[float, float, float] | None = None) -> bool:
        """Iteration ``iteration`` of ``total`` is done; the run is running. False once it has finished.

        ``theta``, the mean theta of the run's executions so far, joins the run's theta history
        (``theta_history``), in the same transaction.
        """
        if not 0 <= iteration <= total or total < 1:
            raise ValueError(f"progress {iteration}/{total} needs 0 <= iteration <= total and total >= 1")
        if theta is not None and (len(theta) != 3 or not all(math.isfinite(v) for v in theta)):
            raise ValueError(f"theta {theta!r} needs 3 finite numbers")
        with self._db.transaction() as tx:
            changed = tx.execute(
                "UPDATE runs SET status = 'running', iteration = ?, total = ?, started_at = COALESCE(started_at, ?) "
                "WHERE id = ? AND " + IN_ACTIVE, (iteration, total, now(), run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
            elif theta is not None:
                self._add_theta(tx, run_id, iteration, theta)
        return bool(changed)

    def theta_history(self, run_id: str) -> tuple[list[int], list[tuple[float, float, float]]]:
        """The iterations and mean thetas its learner reported for a run, oldest first (empty: none yet)."""
        with self._db.snapshot() as conn:
            self._exists(conn, run_id)
            rows = conn.execute("SELECT iteration, theta1, theta2, theta3 FROM run_theta WHERE run_id = ? "
                                "ORDER BY iteration", (run_id,)).fetchall()
        return [row[0] for row in rows], [tuple(row[1:]) for row in rows]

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
                "WHERE id = ? AND " + IN_ACTIVE,
                (status, policy_id, None if error is None else error[:MAX_ERROR_CHARS], now(), status,
                 run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def interrupt(self, run_id: str, iteration: int) -> bool:
        """Its learner stopped with the run under way (it resumes when that learner starts again). False once ended."""
        with self._db.transaction() as tx:
            changed = tx.execute("UPDATE runs SET status = 'interrupted', iteration = MAX(iteration, MIN(?, total)) "
                                 "WHERE id = ? AND " + IN_ACTIVE, (iteration, run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        return bool(changed)

    def mark_stale(self, run_ids: list[str]) -> list[str]:
        """Of ``run_ids``, those still running are now stale: nothing was heard of them for too long."""
        stale = []
        with self._db.transaction() as tx:
            for run_id in run_ids:
                if tx.execute("UPDATE runs SET status = 'stale' WHERE id = ? AND status = 'running'", (run_id,)).rowcount:
                    stale.append(run_id)
        return stale

    def cancel(self, run_id: str) -> StoredRun:
        with self._db.transaction() as tx:
            changed = tx.execute("UPDATE runs SET status = 'cancelled', finished_at = ? "
                                 "WHERE id = ? AND " + IN_ACTIVE, (now(), run_id, *ACTIVE)).rowcount
            if not changed:
                self._exists(tx, run_id)
        run = self.get(run_id)
        if not changed:
            raise Conflict(f"run {run_id} has already {run.status}; only runs not yet ended ({', '.join(ACTIVE)}) "
                           "can be cancelled")
        return run

    @staticmethod
    def _add_theta(tx: sqlite3.Connection, run_id: str, iteration: int, theta: tuple[float, float, float]) -> None:
        tx.execute("INSERT OR REPLACE INTO run_theta (run_id, iteration, theta1, theta2, theta3) VALUES (?, ?, ?, ?, ?)",
                   (run_id, iteration, *map(float, theta)))
        stored = [row[0] for row in tx.execute("SELECT iteration FROM run_theta WHERE run_id = ?", (run_id,))]
        dropped = set(stored) - kept_theta_points(stored)
        tx.executemany("DELETE FROM run_theta WHERE run_id = ? AND iteration = ?", [(run_id, i) for i in dropped])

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


def kept_theta_points(iterations: list[int]) -> set[int]:
    """Which of a run's theta points to keep, at most MAX_THETA_POINTS, spread evenly however long it runs.

    The iterations are cut into cells of a width that doubles as the run goes on (a power of two, the
    smallest that makes fewer than MAX_THETA_POINTS cells up to the newest point); each cell keeps its
    first point, and the newest is kept too, so the curve ends at what the learner reported last. A kept
    point stays kept until its cell merges with the one before it: the history thins, it never shifts.
    """
    newest = max(iterations)
    width = 1
    while newest // width >= MAX_THETA_POINTS - 1:
        width *= 2
    first: dict[int, int] = {}
    for iteration in iterations:
        cell = iteration // width
        first[cell] = min(iteration, first.get(cell, iteration))
    return set(first.values()) | {newest}


def _run(row: tuple) -> StoredRun:
    return StoredRun(row[0], row[1], RunSpec.model_validate_json(row[2]), *row[3:])
