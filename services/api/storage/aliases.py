"""Aliases: a scenario's names for one of its policies ("production", ...), and the kept "latest"."""

from __future__ import annotations

from tendril.api.schemas import RESERVED_ALIASES

from .db import Conflict, Database, NotFound, now
from .policies import PolicyStore


class AliasStore:
    """The aliases table. A write here clears the policies' cached labels, which list their aliases."""

    def __init__(self, db: Database, policies: PolicyStore):
        self._db, self._policies = db, policies

    def resolve(self, scenario: str, alias: str) -> int:
        """The policy id an alias of a scenario points to."""
        if alias == "latest":
            found = self._policies.latest_id(scenario)
        else:
            rows = self._db.read("SELECT policy_id FROM aliases WHERE scenario = ? AND alias = ?", (scenario, alias))
            found = rows[0][0] if rows else None
        if found is None:
            raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
        return found

    def aliases(self, scenario: str) -> list[tuple[str, int]]:
        rows = self._db.read("SELECT alias, policy_id FROM aliases WHERE scenario = ?", (scenario,))
        latest = self._policies.latest_id(scenario)
        return sorted(rows + ([("latest", latest)] if latest is not None else []))

    def set_alias(self, scenario: str, alias: str, policy_id: int) -> None:
        self._refuse_reserved(alias)
        target = self._policies.get(policy_id).meta
        if target.scenario != scenario:
            raise Conflict(f"policy {policy_id} belongs to scenario {target.scenario!r}, not {scenario!r}")
        with self._db.transaction() as tx:
            tx.execute("INSERT INTO aliases (scenario, alias, policy_id, updated_at) VALUES (?, ?, ?, ?) "
                       "ON CONFLICT (scenario, alias) DO UPDATE SET policy_id = excluded.policy_id, "
                       "updated_at = excluded.updated_at", (scenario, alias, policy_id, now()))
            self._policies.labels_changed()

    def delete_alias(self, scenario: str, alias: str) -> None:
        self._refuse_reserved(alias)
        with self._db.transaction() as tx:
            if tx.execute("DELETE FROM aliases WHERE scenario = ? AND alias = ?", (scenario, alias)).rowcount == 0:
                raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
            self._policies.labels_changed()

    @staticmethod
    def _refuse_reserved(alias: str) -> None:
        if alias in RESERVED_ALIASES:
            raise Conflict(f"alias {alias!r} is kept by the registry (it moves to each new version) and cannot be set")
