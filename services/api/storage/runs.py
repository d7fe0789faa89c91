"""Training runs: queued, assigned to a learner, their progress, and how they ended."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sqlalchemy import Connection, case, func, insert, literal, select, update

from tendril.api.schemas import RunRequest, RunSpec

from .db import Conflict, Database, NotFound, now
from .run_theta import MAX_THETA_POINTS, Theta, add_theta, check_theta, kept_theta_points, theta_rows
from .schema import policies, runs

__all__ = ["ACTIVE", "MAX_THETA_POINTS", "RunStore", "StoredRun", "kept_theta_points"]
MAX_ERROR_CHARS = 4000
MAX_REASON_CHARS = 500
# Not ended: a run interrupted with its learner, or gone stale without reports, can still resume or be cancelled.
ACTIVE = ("queued", "running", "interrupted", "stale")
COLUMNS = (runs.c.id, runs.c.status, runs.c.request, runs.c.iteration, runs.c.total, runs.c.policy_id, runs.c.error,
           runs.c.created_at, runs.c.started_at, runs.c.finished_at, runs.c.learner, runs.c.queued_reason)
IS_ACTIVE = runs.c.status.in_(ACTIVE)
# What else a run holds, let go of in the transaction that ends it (its checkpoint, its robots' leases).
EndHook = Callable[[Connection, str], object]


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
    learner: str | None  # the learner the run is assigned to; only its reports count
    queued_reason: str | None = None  # why a queued run waits, e.g. "robot-1 is held by run X"


class RunStore:
    """Runs handed to a learner. The dispatcher reports through report_progress and finish.

    The runs and run_theta tables; the policies table is read, never written, when ``finish`` links a
    policy. ``when_ended`` are the other stores' parts of ending a run, run in its transaction.
    """

    def __init__(self, db: Database, when_ended: Sequence[EndHook] = ()):
        self._db, self._when_ended = db, tuple(when_ended)

    def create(self, request: RunRequest) -> StoredRun:
        run_id = uuid.uuid4().hex
        with self._db.begin() as conn:
            self._db.lock(conn, "run-order")  # seq is computed from what is stored: one creator at a time
            seq = conn.execute(select(func.coalesce(func.max(runs.c.seq), 0) + 1)).scalar_one()
            conn.execute(insert(runs).values(id=run_id, status="queued", scenario=request.scenario,
                                             request=request.model_dump_json(), iteration=0,
                                             total=request.iterations, created_at=now(), seq=seq))
        return self.get(run_id)

    def get(self, run_id: str) -> StoredRun:
        rows = self._db.fetch(select(*COLUMNS).where(runs.c.id == run_id))
        if not rows:
            raise NotFound(f"no run with id {run_id!r}")
        return _run(rows[0])

    def list(self, status: str | None, scenario: str | None, limit: int, offset: int) -> list[StoredRun]:
        """Newest first."""
        query = select(*COLUMNS)
        if status is not None:
            query = query.where(runs.c.status == status)
        if scenario is not None:
            query = query.where(runs.c.scenario == scenario)
        return [_run(row) for row in self._db.fetch(query.order_by(runs.c.seq.desc()).limit(limit).offset(offset))]

    def assign_learner(self, run_id: str, learner: str) -> bool:
        """Record the learner that acknowledged a queued or running run; False if it has one or has ended."""
        return self._update_active(run_id, runs.c.learner.is_(None), learner=learner)

    def reassign(self, run_id: str, old: str | None, new: str) -> bool:
        """Move an active run from learner ``old`` (None: unassigned) to ``new``, if ``old`` still has it.

        A compare-and-set in one UPDATE: of two gateways failing the run over at once, one wins, the
        other gets False. False too once the run has ended.
        """
        holder = runs.c.learner.is_(None) if old is None else runs.c.learner == old
        return self._update_active(run_id, holder, learner=new)

    def requeue(self, run_id: str, old: str | None, reason: str) -> bool:
        """Back to queued, unassigned, with ``reason``, if learner ``old`` still has the run (compare-and-set,
        as ``reassign``); its leases and checkpoint stay. False if another took it or it has ended."""
        holder = runs.c.learner.is_(None) if old is None else runs.c.learner == old
        return self._update_active(run_id, holder, status="queued", learner=None,
                                   queued_reason=reason[:MAX_REASON_CHARS])

    def set_queued_reason(self, run_id: str, reason: str | None) -> None:
        """Why the run waits (None: it no longer does); shown with the run while it is queued."""
        with self._db.begin() as conn:
            value = None if reason is None else reason[:MAX_REASON_CHARS]
            if conn.execute(update(runs).where(runs.c.id == run_id).values(queued_reason=value)).rowcount == 0:
                raise NotFound(f"no run with id {run_id!r}")

    def active_by_learner(self) -> dict[str, int]:
        """How many runs not yet ended each learner is assigned (learners with none are absent)."""
        rows = self._db.fetch(select(runs.c.learner, func.count()).where(IS_ACTIVE, runs.c.learner.is_not(None))
                              .group_by(runs.c.learner))
        return {learner: count for learner, count in rows}

    def queued_unassigned(self, limit: int) -> list[StoredRun]:
        """The queued runs no learner has yet, oldest first: the ones to place."""
        query = select(*COLUMNS).where(runs.c.status == "queued", runs.c.learner.is_(None))
        return [_run(row) for row in self._db.fetch(query.order_by(runs.c.seq).limit(limit))]

    def has_stale(self, learner: str) -> bool:
        """Whether a run assigned to ``learner`` is stale (nothing heard of it for a while)."""
        query = select(runs.c.id).where(runs.c.status == "stale", runs.c.learner == learner).limit(1)
        return bool(self._db.fetch(query))

    def active_of(self, learner: str) -> list[StoredRun]:
        """The runs not yet ended assigned to ``learner``, oldest first."""
        rows = self._db.fetch(select(*COLUMNS).where(IS_ACTIVE, runs.c.learner == learner).order_by(runs.c.seq))
        return [_run(row) for row in rows]

    def report_progress(self, run_id: str, iteration: int, total: int, theta: Theta | None = None) -> bool:
        """Iteration ``iteration`` of ``total`` is done; the run is running. False once it has finished.

        ``theta``, the mean theta of the run's executions so far (3 numbers, or 4 with the centring
        feature), joins the run's theta history (``theta_history``), in the same transaction.
        """
        if not 0 <= iteration <= total or total < 1:
            raise ValueError(f"progress {iteration}/{total} needs 0 <= iteration <= total and total >= 1")
        if theta is not None:
            check_theta(theta)
        with self._db.begin() as conn:
            changed = self._update(conn, run_id, status="running", iteration=iteration, total=total,
                                   started_at=func.coalesce(runs.c.started_at, now()), queued_reason=None)
            if changed and theta is not None:
                add_theta(conn, run_id, iteration, theta)
        return changed

    def theta_history(self, run_id: str) -> tuple[list[int], list[Theta]]:
        """The iterations and mean thetas its learner reported for a run, oldest first (empty: none yet)."""
        with self._db.snapshot() as conn:
            self._exists(conn, run_id)
            return theta_rows(conn, run_id)

    def finish(self, run_id: str, policy_id: int | None, error: str | None) -> bool:
        """The run succeeded (error None) or failed. False, and no change, once it has finished already.

        A ``policy_id`` links that policy to the run, which is how a run gets its policy: the
        policy must exist and name this run in its provenance (Conflict otherwise).
        """
        succeeded = error is None
        with self._db.begin() as conn:
            if policy_id is not None:
                self._check_policy_of_run(conn, run_id, policy_id)
            linked = {} if policy_id is None else {"policy_id": policy_id}
            changed = self._update(conn, run_id, status="succeeded" if succeeded else "failed", **linked,
                                   error=None if succeeded else error[:MAX_ERROR_CHARS], finished_at=now(),
                                   iteration=runs.c.total if succeeded else runs.c.iteration, queued_reason=None)
            self._ended(conn, run_id, changed)
        return changed

    def interrupt(self, run_id: str, iteration: int) -> bool:
        """Its learner stopped with the run under way (it resumes when that learner starts again). False once ended."""
        capped = case((literal(iteration) < runs.c.total, literal(iteration)), else_=runs.c.total)
        with self._db.begin() as conn:
            return self._update(conn, run_id, status="interrupted",
                                iteration=case((runs.c.iteration > capped, runs.c.iteration), else_=capped))

    def mark_stale(self, run_ids: list[str]) -> list[str]:
        """Of ``run_ids``, those still running are now stale: nothing was heard of them for too long."""
        stale = []
        with self._db.begin() as conn:
            for run_id in run_ids:
                if conn.execute(update(runs).where(runs.c.id == run_id, runs.c.status == "running")
                                .values(status="stale")).rowcount:
                    stale.append(run_id)
        return stale

    def cancel(self, run_id: str) -> StoredRun:
        with self._db.begin() as conn:
            changed = self._update(conn, run_id, status="cancelled", finished_at=now(), queued_reason=None)
            self._ended(conn, run_id, changed)
        run = self.get(run_id)
        if not changed:
            raise Conflict(f"run {run_id} has already {run.status}; only runs not yet ended ({', '.join(ACTIVE)}) "
                           "can be cancelled")
        return run

    def _update_active(self, run_id: str, condition, **values) -> bool:
        with self._db.begin() as conn:
            changed = conn.execute(update(runs).where(runs.c.id == run_id, IS_ACTIVE, condition)
                                   .values(**values)).rowcount
            if not changed:
                self._exists(conn, run_id)
        return bool(changed)

    def _update(self, conn: Connection, run_id: str, **values) -> bool:
        """Change an active run; False if it has ended, NotFound if there is none."""
        changed = conn.execute(update(runs).where(runs.c.id == run_id, IS_ACTIVE).values(**values)).rowcount
        if not changed:
            self._exists(conn, run_id)
        return bool(changed)

    def _ended(self, conn: Connection, run_id: str, changed: bool) -> None:
        if changed:
            for hook in self._when_ended:
                hook(conn, run_id)

    @staticmethod
    def _check_policy_of_run(conn: Connection, run_id: str, policy_id: int) -> None:
        row = conn.execute(select(policies.c.run_id).where(policies.c.id == policy_id)).first()
        if row is None:
            raise NotFound(f"no policy with id {policy_id}")
        if row[0] != run_id:
            raise Conflict(f"policy {policy_id} comes from run {row[0]!r}, not from run {run_id!r}")

    @staticmethod
    def _exists(conn: Connection, run_id: str) -> None:
        if conn.execute(select(runs.c.id).where(runs.c.id == run_id)).first() is None:
            raise NotFound(f"no run with id {run_id!r}")


def _run(row) -> StoredRun:
    return StoredRun(row[0], row[1], RunSpec.model_validate_json(row[2]), *row[3:])
