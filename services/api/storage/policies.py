"""Policy versions: their immutable bodies, the robots they were trained on, and their tags."""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass

from cachetools import LRUCache
from sqlalchemy import exists, func, insert, select

from tendril.policy_file import PolicyFile

from .db import Database, NotFound, now
from .schema import aliases, policies, policy_robots, tags
from .upsert import insert_ignoring_duplicates

BODY_CACHE_BYTES = 256 * 1024 * 1024
MAX_CACHED_LABELS = 100_000  # policies whose labels are kept in memory (SQLite only: see PolicyStore)
META = (policies.c.id, policies.c.scenario, policies.c.robot, policies.c.version, policies.c.checksum,
        policies.c.run_id, policies.c.created_at)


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
        self._policies = PolicyCache(cache_bytes)  # versions are immutable: cached for good, on any backend
        # Tags and aliases change. On SQLite only this gateway writes them (one gateway a file), through
        # this object and the AliasStore, and every write clears this cache. On a shared server another
        # gateway may write them at any time, so they are read fresh there: no cache at all.
        self._cache_labels = not db.shared
        self._labels: LRUCache[int, Labels] = LRUCache(maxsize=MAX_CACHED_LABELS)
        self._labels_lock = threading.Lock()
        self._labels_generation = 0  # counts writes of labels: a read that a write overtook caches nothing

    def add(self, policy: PolicyFile) -> tuple[PolicyMeta, bool]:
        """Store a new version, or return the stored one with the same checksum (created=False).

        Versions are numbered 1, 2, ... per (scenario, robot), without gap or duplicate even when
        several gateways store at once: the number is computed under that key's lock.
        Writes the policies and policy_robots tables only: no run is linked here, since a policy
        naming a run proves nothing; ``RunStore.finish`` links it, when the run's learner says so.
        """
        body = canonical_json(policy)
        checksum = checksum_of(body)
        robots = sorted(set(policy.provenance.robot))
        robot, scenario, run_id = ",".join(robots), policy.scenario.name, policy.provenance.run_id
        with self._db.begin() as conn:
            # the checksum covers scenario and robot, so an identical upload queues on the same key
            self._db.lock(conn, f"policy-version:{scenario}\0{robot}")
            row = conn.execute(select(*META).where(policies.c.checksum == checksum)).first()
            if row is not None:
                return PolicyMeta(*row), False
            version = conn.execute(select(func.coalesce(func.max(policies.c.version), 0) + 1).where(
                policies.c.scenario == scenario, policies.c.robot == robot)).scalar_one()
            created_at = now()
            policy_id = conn.execute(insert(policies).values(
                scenario=scenario, robot=robot, version=version, checksum=checksum, run_id=run_id,
                created_at=created_at, body=body).returning(policies.c.id)).scalar_one()
            conn.execute(insert(policy_robots), [{"robot": r, "policy_id": policy_id} for r in robots])
        self.labels_changed()  # "latest" of this scenario moved
        return PolicyMeta(policy_id, scenario, robot, version, checksum, run_id, created_at), True

    def peek(self, policy_id: int) -> StoredPolicy | None:
        """The policy if it is in memory, else None; never touches the database (safe in an event loop)."""
        return self._policies.get(policy_id)

    def peek_labels(self, policy_id: int) -> Labels | None:
        with self._labels_lock:
            return self._labels.get(policy_id)

    def get(self, policy_id: int) -> StoredPolicy:
        cached = self._policies.get(policy_id)
        if cached is not None:
            return cached
        rows = self._db.fetch(select(*META, policies.c.body).where(policies.c.id == policy_id))
        if not rows:
            raise NotFound(f"no policy with id {policy_id}")
        stored = StoredPolicy(PolicyMeta(*rows[0][:-1]), rows[0][-1])
        self._policies.put(stored)
        return stored

    def labels(self, policy_id: int) -> Labels:
        cached = self.peek_labels(policy_id)
        if cached is not None:
            return cached
        scenario = self.get(policy_id).meta.scenario
        generation = self._labels_generation
        with self._db.snapshot() as conn:
            tag_list = list(conn.execute(select(tags.c.tag).where(tags.c.policy_id == policy_id)
                                         .order_by(tags.c.tag)).scalars())
            alias_list = list(conn.execute(select(aliases.c.alias).where(aliases.c.policy_id == policy_id)).scalars())
            latest = conn.execute(select(func.max(policies.c.id)).where(policies.c.scenario == scenario)).scalar()
            labels = Labels(tag_list, sorted(alias_list + (["latest"] if latest == policy_id else [])))
        with self._labels_lock:
            if self._cache_labels and generation == self._labels_generation:
                self._labels[policy_id] = labels
        return labels

    def labels_changed(self) -> None:
        """Forget every policy's labels; called after the commit of each write that moves one (so a
        read that began before the commit either sees the new count and caches nothing, or is cleared)."""
        with self._labels_lock:
            self._labels_generation += 1
            self._labels.clear()

    def latest_id(self, scenario: str) -> int | None:
        """The newest version of a scenario (what its alias "latest" names), None if it has none."""
        return self._db.fetch(select(func.max(policies.c.id)).where(policies.c.scenario == scenario))[0][0]

    def list(self, scenario: str | None, robot: str | None, tag: str | None,
             limit: int, offset: int) -> list[PolicyMeta]:
        """Newest first."""
        query = select(*META)
        if scenario is not None:
            query = query.where(policies.c.scenario == scenario)
        if robot is not None:
            query = query.where(exists().where(policy_robots.c.policy_id == policies.c.id,
                                               policy_robots.c.robot == robot))
        if tag is not None:
            query = query.where(exists().where(tags.c.policy_id == policies.c.id, tags.c.tag == tag))
        rows = self._db.fetch(query.order_by(policies.c.id.desc()).limit(limit).offset(offset))
        return [PolicyMeta(*row) for row in rows]

    def count(self) -> int:
        return self._db.fetch(select(func.count()).select_from(policies))[0][0]

    def add_tags(self, policy_id: int, new_tags: list[str]) -> list[str]:
        self.get(policy_id)
        with self._db.begin() as conn:
            insert_ignoring_duplicates(conn, tags, [{"policy_id": policy_id, "tag": t} for t in new_tags])
        self.labels_changed()
        return self.labels(policy_id).tags

    def remove_tag(self, policy_id: int, tag: str) -> list[str]:
        self.get(policy_id)
        with self._db.begin() as conn:
            gone = conn.execute(tags.delete().where(tags.c.policy_id == policy_id, tags.c.tag == tag)).rowcount
            if gone == 0:
                raise NotFound(f"policy {policy_id} has no tag {tag!r}")
        self.labels_changed()
        return self.labels(policy_id).tags
