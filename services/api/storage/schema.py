"""The registry's tables as the newest migration leaves them (SQLAlchemy Core; the stores query these).

The migrations (``migrations/versions``) are what creates and changes them; this module only
describes the result, so keep the two in step. The tables are linked by foreign keys only: no
trigger, and no store writes another's table.
"""

from __future__ import annotations

from sqlalchemy import (
    Column,
    Double,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    PrimaryKeyConstraint,
    Table,
    Text,
    UniqueConstraint,
)

metadata = MetaData()
# SQLite's WITHOUT ROWID for the tables keyed by their primary key alone (as the first schema made them)
KEYED = {"sqlite_with_rowid": False}

policies = Table(
    "policies", metadata,
    Column("id", Integer, primary_key=True),
    Column("scenario", Text, nullable=False),
    Column("robot", Text, nullable=False),
    Column("version", Integer, nullable=False),
    Column("checksum", Text, nullable=False, unique=True),
    Column("run_id", Text, nullable=False),
    Column("created_at", Text, nullable=False),
    Column("body", LargeBinary, nullable=False),
    UniqueConstraint("scenario", "robot", "version"),
    Index("policies_by_scenario", "scenario", "id"),
)

policy_robots = Table(
    "policy_robots", metadata,
    Column("robot", Text, nullable=False),
    Column("policy_id", Integer, ForeignKey("policies.id"), nullable=False),
    PrimaryKeyConstraint("robot", "policy_id"),
    **KEYED,
)

tags = Table(
    "tags", metadata,
    Column("policy_id", Integer, ForeignKey("policies.id"), nullable=False),
    Column("tag", Text, nullable=False),
    PrimaryKeyConstraint("policy_id", "tag"),
    Index("tags_by_tag", "tag"),
    **KEYED,
)

aliases = Table(
    "aliases", metadata,
    Column("scenario", Text, nullable=False),
    Column("alias", Text, nullable=False),
    Column("policy_id", Integer, ForeignKey("policies.id"), nullable=False),
    Column("updated_at", Text, nullable=False),
    PrimaryKeyConstraint("scenario", "alias"),
    **KEYED,
)

runs = Table(
    "runs", metadata,
    Column("id", Text, primary_key=True),
    Column("status", Text, nullable=False),
    Column("scenario", Text, nullable=False),
    Column("request", Text, nullable=False),
    Column("iteration", Integer, nullable=False),
    Column("total", Integer, nullable=False),
    Column("policy_id", Integer, ForeignKey("policies.id")),
    Column("error", Text),
    Column("created_at", Text, nullable=False),
    Column("started_at", Text),
    Column("finished_at", Text),
    Column("learner", Text),  # the learner the run is assigned to; only its reports count
    Column("queued_reason", Text),  # why a queued run waits (its robots are held, no learner is alive...)
    Column("seq", Integer),  # creation order across gateways (newest first in lists); never null once written
    Index("runs_by_seq", "seq", unique=True),
)

run_theta = Table(
    "run_theta", metadata,
    Column("run_id", Text, ForeignKey("runs.id"), nullable=False),
    Column("iteration", Integer, nullable=False),
    Column("theta1", Double, nullable=False),
    Column("theta2", Double, nullable=False),
    Column("theta3", Double, nullable=False),
    Column("theta4", Double),  # the centring feature's weight; null for 3-feature runs
    PrimaryKeyConstraint("run_id", "iteration"),
    **KEYED,
)

# The newest checkpoint of each active run, so that another learner can resume it (one row a run).
checkpoints = Table(
    "checkpoints", metadata,
    Column("run_id", Text, ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True),
    Column("seq", Integer, nullable=False),
    Column("body", LargeBinary, nullable=False),
    Column("updated_at", Text, nullable=False),
)

# A robot is held by at most one run: the primary key is the robot.
leases = Table(
    "leases", metadata,
    Column("robot", Text, primary_key=True),
    Column("run_id", Text, ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
    Column("acquired_at", Text, nullable=False),
    Index("leases_by_run", "run_id"),
)
