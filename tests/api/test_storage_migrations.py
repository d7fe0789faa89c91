"""Registries written before Alembic (PRAGMA user_version 1, 2 and 3) open and are upgraded in place, their
data intact; a registry newer than the code is refused in one line, as is a location that is no registry."""

import sqlite3
import threading

import pytest
from sqlalchemy import inspect

from tendril.api.schemas import RunRequest
from tendril.api.storage import SCHEMA_VERSION, open_registry
from tendril.api.storage.migrate import newest_revision, schema_revision
from tendril.errors import InputError
from tendril.processes import free_port

# The DDL of the hand-written schema, as services/api/storage/db.py had it at user_version 3 (copied here:
# the code no longer has it). Version 1 had no runs.learner and no run_theta; version 2 no run_theta.
RUN_THETA_V3 = """
CREATE TABLE IF NOT EXISTS run_theta (
    run_id TEXT NOT NULL REFERENCES runs (id),
    iteration INTEGER NOT NULL,
    theta1 REAL NOT NULL,
    theta2 REAL NOT NULL,
    theta3 REAL NOT NULL,
    PRIMARY KEY (run_id, iteration)
) WITHOUT ROWID;
"""
SCHEMA_V3 = """
CREATE TABLE policies (
    id INTEGER PRIMARY KEY,
    scenario TEXT NOT NULL,
    robot TEXT NOT NULL,
    version INTEGER NOT NULL,
    checksum TEXT NOT NULL UNIQUE,
    run_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    body BLOB NOT NULL,
    UNIQUE (scenario, robot, version)
);
CREATE INDEX policies_by_scenario ON policies (scenario, id);
CREATE TABLE policy_robots (
    robot TEXT NOT NULL,
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    PRIMARY KEY (robot, policy_id)
) WITHOUT ROWID;
CREATE TABLE tags (
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    tag TEXT NOT NULL,
    PRIMARY KEY (policy_id, tag)
) WITHOUT ROWID;
CREATE INDEX tags_by_tag ON tags (tag);
CREATE TABLE aliases (
    scenario TEXT NOT NULL,
    alias TEXT NOT NULL,
    policy_id INTEGER NOT NULL REFERENCES policies (id),
    updated_at TEXT NOT NULL,
    PRIMARY KEY (scenario, alias)
) WITHOUT ROWID;
CREATE TABLE runs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    scenario TEXT NOT NULL,
    request TEXT NOT NULL,
    iteration INTEGER NOT NULL,
    total INTEGER NOT NULL,
    policy_id INTEGER REFERENCES policies (id),
    error TEXT,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    learner TEXT
);
""" + RUN_THETA_V3
SCHEMA_V2 = SCHEMA_V3.replace(RUN_THETA_V3, "")
SCHEMA_V1 = SCHEMA_V2.replace(",\n    learner TEXT\n", "\n")
OLD_SCHEMAS = {1: SCHEMA_V1, 2: SCHEMA_V2, 3: SCHEMA_V3}
REQUEST = RunRequest(scenario="planar", robots=["tendril-1"], iterations=100).model_dump_json()
# runs whose ids sort against the order they were made in: the upgrade must keep the order, not sort by id
OLD_RUNS = ["zz-first", "mm-second", "aa-third"]


def old_registry(path, version: int) -> None:
    """A registry file as the gateway of user_version ``version`` left it, with a policy, tag, alias and runs."""
    with sqlite3.connect(path) as db:
        db.executescript(f"BEGIN; {OLD_SCHEMAS[version]} PRAGMA user_version={version}; COMMIT;")
        db.execute("INSERT INTO policies VALUES (1, 'planar', 'tendril-1', 1, 'sha256:aa', 'zz-first', "
                   "'2025-01-01T00:00:00.000+00:00', x'7b7d')")
        db.execute("INSERT INTO policy_robots VALUES ('tendril-1', 1)")
        db.execute("INSERT INTO tags VALUES (1, 'candidate')")
        db.execute("INSERT INTO aliases VALUES ('planar', 'production', 1, '2025-01-01T00:00:00.000+00:00')")
        for run_id in OLD_RUNS:
            db.execute("INSERT INTO runs (id, status, scenario, request, iteration, total, created_at) "
                       "VALUES (?, 'running', 'planar', ?, 40, 100, '2025-01-01T00:00:00.000+00:00')",
                       (run_id, REQUEST))
        if version >= 2:
            db.execute("UPDATE runs SET learner = 'old-learner' WHERE id = 'zz-first'")
        if version >= 3:
            db.execute("INSERT INTO run_theta VALUES ('zz-first', 40, 1.0, 2.0, 3.0)")


@pytest.mark.parametrize("version", sorted(OLD_SCHEMAS))
def test_a_registry_of_the_hand_written_schema_is_upgraded_in_place(tmp_path, version):
    path = tmp_path / "old.db"
    old_registry(path, version)
    registry = open_registry(path)
    policy = registry.policies.get(1)
    assert policy.body == b"{}" and policy.meta.checksum == "sha256:aa"
    assert registry.policies.labels(1).tags == ["candidate"]
    assert registry.aliases.resolve("planar", "production") == 1 == registry.aliases.resolve("planar", "latest")
    assert [r.id for r in registry.runs.list(None, None, 10, 0)] == OLD_RUNS[::-1]  # newest first, as stored
    first = registry.runs.get("zz-first")
    assert first.iteration == 40 and first.learner == ("old-learner" if version >= 2 else None)
    assert registry.runs.theta_history("zz-first") == (([40], [(1.0, 2.0, 3.0)]) if version >= 3 else ([], []))
    # what the new revisions added works on the old data
    new = registry.runs.create(RunRequest.model_validate_json(REQUEST))
    assert registry.runs.list(None, None, 1, 0)[0].id == new.id
    assert registry.runs.reassign("zz-first", first.learner, "new-learner")
    assert registry.runs.report_progress("zz-first", 50, 100, (1.0, 2.0, 3.0, 4.0))
    assert registry.leases.acquire("zz-first", ["tendril-1"]) == {} and registry.checkpoints.put("zz-first", 1, b"c")
    with registry.db.engine.connect() as conn:
        assert schema_revision(conn) == newest_revision()
    registry.close()
    with sqlite3.connect(path) as db:  # a gateway from before Alembic refuses the file now (it reads 0 to 3)
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 4
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert db.execute("PRAGMA foreign_key_check").fetchall() == []
    reopened = open_registry(path)  # opens again, nothing left to do
    assert reopened.runs.get(new.id).id == new.id
    reopened.close()


def test_a_new_sqlite_registry_keeps_its_durability_settings(tmp_path):
    registry = open_registry(tmp_path / "registry.db")
    assert registry.db.read("PRAGMA journal_mode") == [("wal",)]
    assert registry.db.read("PRAGMA synchronous") == [(2,)]  # FULL
    assert registry.db.read("PRAGMA foreign_keys") == [(1,)]
    assert registry.db.read("PRAGMA busy_timeout") == [(10000,)]
    assert inspect(registry.db.engine).get_table_names() == sorted(
        ["alembic_version", "aliases", "checkpoints", "leases", "policies", "policy_robots", "run_theta", "runs",
         "tags"])
    registry.close()


def test_a_registry_newer_than_the_code_is_refused_in_one_line(registry_location):
    registry = open_registry(registry_location)
    with registry.db.transaction() as tx:
        tx.execute("UPDATE alembic_version SET version_num = '9999_from_the_future'")
    registry.close()
    with pytest.raises(InputError) as refused:
        open_registry(registry_location)
    message = str(refused.value)
    assert "schema revision 9999_from_the_future, newer than this gateway knows" in message
    assert "\n" not in message and "pg-test-secret" not in message  # one line, no password


@pytest.mark.parametrize(("sql", "refusal"), [
    ("PRAGMA user_version=7", "has registry schema 7 but no Alembic revision"),
    ("CREATE TABLE something (x)", "has tables but no registry schema"),
])
def test_a_sqlite_file_that_is_no_registry_of_ours_is_refused(tmp_path, sql, refusal):
    path = tmp_path / "odd.db"
    with sqlite3.connect(path) as db:
        db.execute(sql)
    with pytest.raises(InputError, match=refusal):
        open_registry(path)


def test_a_file_that_is_no_database_is_refused_in_one_line(tmp_path):
    not_a_database = tmp_path / "notes.db"
    not_a_database.write_bytes(b"these are not the tables you are looking for" * 100)
    with pytest.raises(InputError, match="cannot open the registry database .*notes.db: file is not a database"):
        open_registry(not_a_database)


def test_an_unreachable_server_is_one_line_without_its_password(tmp_path):
    with pytest.raises(InputError) as refused:
        open_registry(f"postgresql://tendril:very-secret@127.0.0.1:{free_port()}/registry")
    message = str(refused.value)
    assert message.startswith("cannot open the registry database postgresql+psycopg://tendril:***@127.0.0.1:")
    assert "very-secret" not in message and "\n" not in message


def test_two_gateways_starting_on_one_empty_postgres_database_migrate_once(postgres):
    name = postgres.create_database(template=None)
    url, opened, failed = postgres.url(name), [], []

    def start() -> None:
        try:
            opened.append(open_registry(url))
        except Exception as exc:  # a race lost would show here
            failed.append(exc)

    threads = [threading.Thread(target=start) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert failed == [] and len(opened) == 3
    with opened[0].db.engine.connect() as conn:
        assert schema_revision(conn) == newest_revision()
    for registry in opened:
        registry.close()
    postgres.drop_database(name)
