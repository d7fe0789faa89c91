"""Run checkpoints: the newest state a learner saved of each active run, so that another can resume it."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import Connection, insert, select, update

from tendril.errors import InputError

from .db import Conflict, Database, NotFound, now
from .runs import ACTIVE
from .schema import checkpoints, runs

MAX_CHECKPOINT_BYTES = 16 * 1024 * 1024


@dataclass(frozen=True)
class StoredCheckpoint:
    run_id: str
    seq: int
    body: bytes
    updated_at: str


class CheckpointStore:
    """The checkpoints table: one row a run, the one with the highest seq. A run's row goes when it ends."""

    def __init__(self, db: Database):
        self._db = db

    def put(self, run_id: str, seq: int, body: bytes) -> bool:
        """Keep ``body`` as the run's checkpoint if ``seq`` is newer than the stored one's (False: it is not,
        and the stored one stays). NotFound for an unknown run, Conflict for one that has ended."""
        if len(body) > MAX_CHECKPOINT_BYTES:
            raise InputError(f"a checkpoint of {len(body)} bytes is over the {MAX_CHECKPOINT_BYTES} allowed")
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**31:
            raise InputError(f"checkpoint seq {seq!r} must be a whole number from 0 to {2**31 - 1}")
        with self._db.begin() as conn:
            # the run's row, locked: a finish or cancel of the run waits for this put, or this put sees it ended
            row = conn.execute(select(runs.c.status).where(runs.c.id == run_id).with_for_update()).first()
            if row is None:
                raise NotFound(f"no run with id {run_id!r}")
            if row[0] not in ACTIVE:
                raise Conflict(f"run {run_id} has already {row[0]}: its checkpoints are gone")
            stored = conn.execute(select(checkpoints.c.seq).where(checkpoints.c.run_id == run_id)).scalar()
            values = {"seq": seq, "body": body, "updated_at": now()}
            if stored is None:
                conn.execute(insert(checkpoints).values(run_id=run_id, **values))
            elif seq > stored:
                conn.execute(update(checkpoints).where(checkpoints.c.run_id == run_id).values(**values))
            else:
                return False
        return True

    def get(self, run_id: str) -> StoredCheckpoint | None:
        rows = self._db.fetch(select(checkpoints.c.run_id, checkpoints.c.seq, checkpoints.c.body,
                                     checkpoints.c.updated_at).where(checkpoints.c.run_id == run_id))
        return StoredCheckpoint(*rows[0]) if rows else None

    def delete(self, run_id: str) -> None:
        with self._db.begin() as conn:
            self.delete_in(conn, run_id)

    @staticmethod
    def delete_in(conn: Connection, run_id: str) -> None:
        """Delete inside a caller's transaction (the one that ends the run)."""
        conn.execute(checkpoints.delete().where(checkpoints.c.run_id == run_id))
