"""A run's mean theta as its learner reported it: at most MAX_THETA_POINTS rows a run, thinned evenly."""

from __future__ import annotations

import math

from sqlalchemy import Connection, select

from .schema import run_theta
from .upsert import upsert

MAX_THETA_POINTS = 500  # of a run's theta history: a plot's worth, 48 bytes of row each
THETA_SIZES = (3, 4)  # the paper's three features, or those and the centring feature
Theta = tuple[float, ...]


def check_theta(theta: Theta) -> None:
    if len(theta) not in THETA_SIZES or not all(math.isfinite(v) for v in theta):
        raise ValueError(f"theta {theta!r} needs 3 finite numbers (or 4, with the centring feature)")


def add_theta(conn: Connection, run_id: str, iteration: int, theta: Theta) -> None:
    """Store one report of a run's mean theta, then thin the run's history to what ``kept_theta_points`` keeps."""
    values = [float(v) for v in theta]
    upsert(conn, run_theta, {"run_id": run_id, "iteration": iteration, "theta1": values[0], "theta2": values[1],
                             "theta3": values[2], "theta4": values[3] if len(values) == 4 else None},
           key=["run_id", "iteration"])
    stored = list(conn.execute(select(run_theta.c.iteration).where(run_theta.c.run_id == run_id)).scalars())
    dropped = set(stored) - kept_theta_points(stored)
    if dropped:
        conn.execute(run_theta.delete().where(run_theta.c.run_id == run_id, run_theta.c.iteration.in_(dropped)))


def theta_rows(conn: Connection, run_id: str) -> tuple[list[int], list[Theta]]:
    """The iterations and thetas stored for a run, oldest first; each theta as long as it was reported."""
    rows = conn.execute(select(run_theta.c.iteration, run_theta.c.theta1, run_theta.c.theta2, run_theta.c.theta3,
                               run_theta.c.theta4).where(run_theta.c.run_id == run_id)
                        .order_by(run_theta.c.iteration)).all()
    return ([row[0] for row in rows],
            [tuple(row[1:4]) if row[4] is None else tuple(row[1:5]) for row in rows])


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
