"""The registry's SQLite file. Every SQL statement of the API lives in this package.

``db`` holds the connection, schema, migrations and transactions; ``policies``,
``aliases`` and ``runs`` each the tables of their concern. No store writes
another's table: an uploaded policy names its run, but only ``RunStore.finish``
(called when the run's learner reports success) links the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .aliases import AliasStore
from .db import SCHEMA_VERSION, Conflict, Database, NotFound
from .policies import Labels, PolicyMeta, PolicyStore, StoredPolicy
from .runs import RunStore, StoredRun

__all__ = ["SCHEMA_VERSION", "AliasStore", "Conflict", "Database", "Labels", "NotFound", "PolicyMeta",
           "PolicyStore", "Registry", "RunStore", "StoredPolicy", "StoredRun", "open_registry"]


@dataclass(frozen=True)
class Registry:
    """Everything the gateway stores, over one database."""

    db: Database
    policies: PolicyStore
    aliases: AliasStore
    runs: RunStore

    def close(self) -> None:
        self.db.close()


def open_registry(path: Path) -> Registry:
    db = Database(path)
    policies = PolicyStore(db)
    return Registry(db, policies, AliasStore(db, policies), RunStore(db))
