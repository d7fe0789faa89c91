"""Aliases: a scenario's names for one of its policies ("production", ...), and the kept "latest"."""

from __future__ import annotations

from sqlalchemy import select

from tendril.api.schemas import RESERVED_ALIASES

from .db import Conflict, Database, NotFound, now
from .policies import PolicyStore
from .schema import aliases
from .upsert import upsert


class AliasStore:
    """The aliases table, read fresh on every call (another gateway may move an alias at any time).
    A write here clears the policies' cached labels, which list their aliases."""

    def __init__(self, db: Database, policies: PolicyStore):
        self._db, self._policies = db, policies

    def resolve(self, scenario: str, alias: str) -> int:
        """The policy id an alias of a scenario points to."""
        if alias == "latest":
            found = self._policies.latest_id(scenario)
        else:
            rows = self._db.fetch(select(aliases.c.policy_id).where(aliases.c.scenario == scenario,
                                                                    aliases.c.alias == alias))
            found = rows[0][0] if rows else None
        if found is None:
            raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
        return found

    def aliases(self, scenario: str) -> list[tuple[str, int]]:
        rows = [tuple(row) for row in self._db.fetch(select(aliases.c.alias, aliases.c.policy_id)
                                                     .where(aliases.c.scenario == scenario))]
        latest = self._policies.latest_id(scenario)
        return sorted(rows + ([("latest", latest)] if latest is not None else []))

    def set_alias(self, scenario: str, alias: str, policy_id: int) -> None:
        """Point the alias at the policy: one upsert, so a reader sees the old target or the new, never none."""
        self._refuse_reserved(alias)
        target = self._policies.get(policy_id).meta
        if target.scenario != scenario:
            raise Conflict(f"policy {policy_id} belongs to scenario {target.scenario!r}, not {scenario!r}")
        with self._db.begin() as conn:
            upsert(conn, aliases, {"scenario": scenario, "alias": alias, "policy_id": policy_id,
                                   "updated_at": now()}, key=["scenario", "alias"])
        self._policies.labels_changed()

    def delete_alias(self, scenario: str, alias: str) -> None:
        self._refuse_reserved(alias)
        with self._db.begin() as conn:
            if conn.execute(aliases.delete().where(aliases.c.scenario == scenario,
                                                   aliases.c.alias == alias)).rowcount == 0:
                raise NotFound(f"scenario {scenario!r} has no alias {alias!r}")
        self._policies.labels_changed()

    @staticmethod
    def _refuse_reserved(alias: str) -> None:
        if alias in RESERVED_ALIASES:
            raise Conflict(f"alias {alias!r} is kept by the registry (it moves to each new version) and cannot be set")
