"""Robot leases: a robot is held by at most one run, for as long as that run has not ended."""

from __future__ import annotations

from sqlalchemy import Connection, select

from .db import Conflict, Database, NotFound, now
from .runs import ACTIVE
from .schema import leases, runs
from .upsert import insert_ignoring_duplicates

MAX_ROBOTS_A_RUN = 1024


class LeaseStore:
    """The leases table (the robot is its primary key). A run's leases go when it ends."""

    def __init__(self, db: Database):
        self._db = db

    def acquire(self, run_id: str, robots: list[str]) -> dict[str, str]:
        """Lease all of ``robots`` to the run, or none: {} on success (also when the run holds them already),
        else {robot: the run holding it} for each robot another run holds, and nothing is taken.

        Two gateways leasing one robot at once: the robot's key lets one insert, the other's insert waits
        for it to commit, finds the row, and reports that run.
        """
        wanted = sorted(set(robots))  # one order for every caller: two acquires cannot deadlock
        if len(wanted) > MAX_ROBOTS_A_RUN:
            raise ValueError(f"a run may lease at most {MAX_ROBOTS_A_RUN} robots, not {len(wanted)}")
        if not wanted:
            return {}
        try:
            with self._db.begin() as conn:
                status = conn.execute(select(runs.c.status).where(runs.c.id == run_id).with_for_update()).scalar()
                if status is None:
                    raise NotFound(f"no run with id {run_id!r}")
                if status not in ACTIVE:
                    raise Conflict(f"run {run_id} has already {status}: it can hold no robot")
                rows = [{"robot": r, "run_id": run_id, "acquired_at": now()} for r in wanted]
                insert_ignoring_duplicates(conn, leases, rows)
                holders = conn.execute(select(leases.c.robot, leases.c.run_id).where(leases.c.robot.in_(wanted)))
                conflicts = {robot: holder for robot, holder in holders if holder != run_id}
                if conflicts:
                    raise _Held(conflicts)  # all or none: rolls back the robots this call did take
        except _Held as held:
            return held.conflicts
        return {}

    def release(self, run_id: str) -> list[str]:
        """Free the run's robots; the ones freed, sorted."""
        with self._db.begin() as conn:
            return self.release_in(conn, run_id)

    def holders(self) -> dict[str, str]:
        """Every leased robot and the run holding it."""
        return {robot: run_id for robot, run_id in self._db.fetch(select(leases.c.robot, leases.c.run_id))}

    def held_by(self, run_id: str) -> list[str]:
        return sorted(r for (r,) in self._db.fetch(select(leases.c.robot).where(leases.c.run_id == run_id)))

    @staticmethod
    def release_in(conn: Connection, run_id: str) -> list[str]:
        """Release inside a caller's transaction (the one that ends the run)."""
        freed = conn.execute(leases.delete().where(leases.c.run_id == run_id).returning(leases.c.robot)).scalars()
        return sorted(freed)


class _Held(Exception):
    def __init__(self, conflicts: dict[str, str]):
        super().__init__(conflicts)
        self.conflicts = conflicts
