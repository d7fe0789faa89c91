"""Policy versions: their immutable bodies, the robots they were trained on, and their tags."""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass, replace

from cachetools import LRUCache

from tendril.policy_file import PolicyFile

from .db import Database, NotFound, now

BODY_CACHE_BYTES = 256 * 1024 * 1024
META_COLUMNS = "p.id, p.scenario, p.robot, p.version, p.checksum, p.run_id, p.created_at"


@dataclass(frozen=True)
class PolicyMeta:
    id: int
    scenario: str
    robot: str
    version: int
    checksum: str
    run_id: str
    created_at: str


@dataclass(frozen=True)
class Labels:
    tags: list[str]
    aliases: list[str]


@dataclass(frozen=True)
class StoredPolicy:
    meta: PolicyMeta
    body: bytes  # the canonical JSON; its sha256 is meta.checksum


def canonical_json(policy: PolicyFile) -> bytes:
    """The stored form of a policy: sorted keys, no spaces, defaults filled in.

    Two uploads that mean the same policy give the same bytes, hence the same
    checksum, whatever key order or whitespace the client used.
    """
    return json.dumps(policy.model_dump(mode="json"), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False).encode()


def checksum_of(body: bytes) -> str:
    return "sha256:" + hashlib.sha256(body).hexdigest()


class PolicyCache:
    """Least-recently-used stored policies, bounded by the total size of their bodies.

    A cachetools LRU sized by body length, behind a lock (request threads share it; cachetools
    caches are not thread-safe). A body larger than the whole budget is served, not cached.
    """

    def __init__(self, budget: int):
        self._items: LRUCache[int, StoredPolicy] = LRUCache(maxsize=budget, getsizeof=_body_size)
        self._lock = threading.Lock()

    def get(self, policy_id: int) -> StoredPolicy | None:
        with self._lock:
            return self._items.get(policy_id)  # a hit becomes the most recently used

    def put(self, stored: StoredPolicy) -> None:
        with self._lock:
            if stored.meta.id in self._items:
                return
            try:
                self._items[stored.meta.id] = stored  # evicts the least recently used until it fits
            except ValueError:  # larger than the budget on its own
                pass


def _body_size(stored: StoredPolicy) -> int:
    return len(stored.body)


class PolicyStore:
    """The policies, policy_robots and tags tables; reads the aliases table for a policy's labels."""

    def __init__(self, db: Database, cache_bytes: int = BODY_CACHE_BYTES):
        self._db = db
        self._policies = PolicyCache(cache_bytes)  # versions are immutable: cached for good
        # Tags and aliases change, but only through this object and the AliasStore: every write
        # clears this cache (inside its transaction) instead of every read asking SQLite.
        self._labels: dict[int, Labels] = {}

    def add(self, policy: PolicyFile) -> tuple[PolicyMeta, bool]:
        """Store a new version, or return the stored one with the same checksum (created=False).

        Writes the policies and policy_robots tables only: no run is linked here, since a policy
        naming a run proves nothing; ``RunStore.finish`` links it, when the run's learner says so.
        """
        body = canonical_json(policy)
        checksum = checksum_of(body)
        robots = sorted(set(policy.provenance.robot))
        robot, scenario, run_id = ",".join(robots), policy.scenario.name, policy.provenance.run_id
        with self._db.transaction() as tx:
            row = tx.execute(f"SELECT {META_COLUMNS} FROM policies p WHERE checksum = ?", (checksum,)).fetchone()
            if row is not None:
                return PolicyMeta(*row), False
            version = tx.execute("SELECT COALESCE(MAX(version), 0) + 1 FROM policies WHERE scenario = ? AND robot = ?",
                                 (scenario, robot)).fetchone()[0]
            meta = PolicyMeta(0, scenario, robot, version, checksum, run_id, now())
            cur = tx.execute("INSERT INTO policies (scenario, robot, version, checksum, run_id, created_at, body) "
                             "VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (scenario, robot, version, checksum, run_id, meta.created_at, body))
            meta = replace(meta, id=cur.lastrowid)
            tx.executemany("INSERT INTO policy_robots (robot, policy_id) VALUES (?, ?)", [(r, meta.id) for r in robots])
            self.labels_changed()  # "latest" of this scenario moved
        return meta, True

    def peek(self, policy_id: int) -> StoredPolicy | None:
        """The policy if it is in memory, else None; never touches the database (safe in an event loop)."""
        return self._policies.get(policy_id)

    def peek_labels(self, policy_id: int) -> Labels | None:
        return self._labels.get(policy_id)

    def get(self, policy_id: int) -> StoredPolicy:
        cached = self._policies.get(policy_id)
        if cached is not None:
            return cached
        rows = self._db.read(f"SELECT {META_COLUMNS}, p.body FROM policies p WHERE id = ?", (policy_id,))
        if not rows:
            raise NotFound(f"no policy with id {policy_id}")
        stored = StoredPolicy(PolicyMeta(*rows[0][:-1]), rows[0][-1])
        self._policies.put(stored)
        return stored

    def labels(self, policy_id: int) -> Labels:
        cached = self._labels.get(policy_id)
        if cached is not None:
            return cached
        scenario = self.get(policy_id).meta.scenario
        with self._db.snapshot() as conn:
            tags = [t for (t,) in conn.execute("SELECT tag FROM tags WHERE policy_id = ? ORDER BY tag", (policy_id,))]
            aliases = [a for (a,) in conn.execute("SELECT alias FROM aliases WHERE policy_id = ?", (policy_id,))]
            latest = conn.execute("SELECT MAX(id) FROM policies WHERE scenario = ?", (scenario,)).fetchone()[0]
            labels = Labels(tags, sorted(aliases + (["latest"] if latest == policy_id else [])))
            self._labels[policy_id] = labels
        return labels

    def labels_changed(self) -> None:
        """Forget every policy's labels; called inside the transaction of each write that moves one."""
        self._labels.clear()

    def latest_id(self, scenario: str) -> int | None:
        """The newest version of a scenario (what its alias "latest" names), None if it has none."""
        return self._db.read("SELECT MAX(id) FROM policies WHERE scenario = ?", (scenario,))[0][0]

    def list(self, scenario: str | None, robot: str | None, tag: str | None,
             limit: int, offset: int) -> list[PolicyMeta]:
        """Newest first."""
        where, params = ["1"], []
        if scenario is not None:
            where.append("p.scenario = ?")
            params.append(scenario)
        if robot is not None:
            where.append("EXISTS (SELECT 1 FROM policy_robots r WHERE r.policy_id = p.id AND r.robot = ?)")
            params.append(robot)
        if tag is not None:
            where.append("EXISTS (SELECT 1 FROM tags t WHERE t.policy_id = p.id AND t.tag = ?)")
            params.append(tag)
        rows = self._db.read(f"SELECT {META_COLUMNS} FROM policies p WHERE {' AND '.join(where)} "
                             "ORDER BY p.id DESC LIMIT ? OFFSET ?", (*params, limit, offset))
        return [PolicyMeta(*row) for row in rows]

    def count(self) -> int:
        return self._db.read("SELECT COUNT(*) FROM policies")[0][0]

    def add_tags(self, policy_id: int, tags: list[str]) -> list[str]:
        self.get(policy_id)
        with self._db.transaction() as tx:
            tx.executemany("INSERT OR IGNORE INTO tags (policy_id, tag) VALUES (?, ?)", [(policy_id, t) for t in tags])
            self.labels_changed()
        return self.labels(policy_id).tags

    def remove_tag(self, policy_id: int, tag: str) -> list[str]:
        self.get(policy_id)
        with self._db.transaction() as tx:
            if tx.execute("DELETE FROM tags WHERE policy_id = ? AND tag = ?", (policy_id, tag)).rowcount == 0:
                raise NotFound(f"policy {policy_id} has no tag {tag!r}")
            self.labels_changed()
        return self.labels(policy_id).tags
