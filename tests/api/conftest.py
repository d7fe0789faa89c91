"""Fixtures of the API tests: apps over a fresh database each, with a learner that trains for real.

The REST tests run twice, on a SQLite file and on a real PostgreSQL server (tests/helpers/postgres.py,
one server a session, a database a test copied from a migrated template). The modules in
SQLITE_ONLY stay on SQLite, for the reason given.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.helpers.gateway import TrainingDispatcher, api_settings, train_policy
from tests.helpers.postgres import TEMPLATE, PostgresServer, start_server
from fastapi.testclient import TestClient
from tendril.api.app import create_app
from tendril.api.settings import ApiSettings
from tendril.api.storage import Registry, open_registry

from tendril.policy_file import PolicyFile

BACKENDS = ("sqlite", "postgresql")
SQLITE_ONLY = {
    "test_durability.py": "its subject is SQLite's own fsync of the write-ahead log (WAL, synchronous=FULL)",
    "test_web.py": "web pages: they render what the same store calls return to the REST tests",
    "test_web_compare.py": "web pages, as test_web.py",
    "test_web_edit.py": "a browser test, against a gateway process over a file",
    "test_web_runs.py": "web pages, as test_web.py",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The PostgreSQL variants of the SQLITE_ONLY modules' tests are not collected (not run, not skipped)."""
    kept, dropped = [], []
    for item in items:
        callspec = getattr(item, "callspec", None)
        on_postgres = callspec is not None and callspec.params.get("registry_backend") == "postgresql"
        (dropped if on_postgres and item.path.name in SQLITE_ONLY else kept).append(item)
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = kept


@pytest.fixture(autouse=True)
def no_gateway_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The developer's own TENDRIL_API_* settings must not change what a test sees."""
    for name in ApiSettings.model_fields:
        monkeypatch.delenv(f"TENDRIL_{name.upper()}", raising=False)


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """One PostgreSQL server for the session, with the registry template migrated; stopped at the end."""
    server = start_server()
    try:
        open_registry(server.url(TEMPLATE)).close()  # each test's database is a copy: no migration a test
        yield server
    finally:
        server.stop()


@pytest.fixture(params=BACKENDS)
def registry_backend(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture()
def registry_location(registry_backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[str]:
    """Where a test's registry lives: a file in tmp_path, or a fresh database on the session's server."""
    if registry_backend == "sqlite":
        yield str(tmp_path / "registry.db")
        return
    server: PostgresServer = request.getfixturevalue("postgres")
    name = server.create_database()
    try:
        yield server.url(name)
    finally:
        server.drop_database(name)


@pytest.fixture()
def registry(registry_location: str) -> Iterator[Registry]:
    """The stores over the test's registry, without an app."""
    opened = open_registry(registry_location)
    yield opened
    opened.close()


@pytest.fixture()
def learners() -> list[TrainingDispatcher]:
    """The dispatchers the apps of a test built, to steer them (the gate) and inspect them."""
    return []


@pytest.fixture()
def make_client(tmp_path: Path, registry_location: str, learners: list[TrainingDispatcher]) -> Iterator:
    clients: list[TestClient] = []

    def make(**overrides) -> TestClient:
        def dispatcher(registry: Registry) -> TrainingDispatcher:
            learners.append(TrainingDispatcher(registry))
            return learners[-1]

        settings = api_settings(tmp_path, **{"db": registry_location, **overrides})
        client = TestClient(create_app(settings, dispatcher=dispatcher))
        clients.append(client.__enter__())
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture()
def client(make_client) -> TestClient:
    return make_client()


@pytest.fixture(scope="session")
def policy() -> PolicyFile:
    return train_policy()


@pytest.fixture(scope="session")
def policy_json(policy: PolicyFile) -> str:
    return policy.model_dump_json()
