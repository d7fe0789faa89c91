"""The registry's database: a SQLite file or a PostgreSQL server. Every SQL statement of the API lives here.

``db`` holds the engine, transactions and locks, ``schema`` the tables, ``migrate`` (with
``migrations/``) their Alembic migrations; ``policies``, ``aliases``, ``runs`` (with
``run_theta``), ``checkpoints`` and ``leases`` each the tables of their concern. No store writes
another's table: an uploaded policy names its run, but only ``RunStore.finish`` (called when
the run's learner reports success) links the two; ending a run drops its checkpoint and its
leases through those stores' own functions, in the same transaction.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.engine import URL

from .aliases import AliasStore
from .checkpoints import MAX_CHECKPOINT_BYTES, CheckpointStore, StoredCheckpoint
from .db import Conflict, Database, NotFound
from .leases import LeaseStore
from .migrate import SCHEMA_VERSION
from .policies import Labels, PolicyMeta, PolicyStore, StoredPolicy
from .runs import RunStore, StoredRun

__all__ = ["MAX_CHECKPOINT_BYTES", "SCHEMA_VERSION", "AliasStore", "CheckpointStore", "Conflict", "Database",
           "Labels", "LeaseStore", "NotFound", "PolicyMeta", "PolicyStore", "Registry", "RunStore",
           "StoredCheckpoint", "StoredPolicy", "StoredRun", "open_registry"]


@dataclass(frozen=True)
class Registry:
    """Everything the gateway stores, over one database."""

    db: Database
    policies: PolicyStore
    aliases: AliasStore
    runs: RunStore
    checkpoints: CheckpointStore
    leases: LeaseStore

    def close(self) -> None:
        self.db.close()


def open_registry(where: str | Path | URL) -> Registry:
    """The registry at ``where`` (a SQLite file path or a URL: ``urls.registry_url``), at the newest schema."""
    db = Database(where)
    policies, checkpoints, leases = PolicyStore(db), CheckpointStore(db), LeaseStore(db)
    runs = RunStore(db, when_ended=(checkpoints.delete_in, leases.release_in))
    return Registry(db, policies, AliasStore(db, policies), runs, checkpoints, leases)
