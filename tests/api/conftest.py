"""Fixtures of the API tests: apps over a fresh database each, with a learner that trains for real."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.helpers.gateway import TrainingDispatcher, api_settings, train_policy
from fastapi.testclient import TestClient
from tendril.api.app import create_app
from tendril.api.settings import ApiSettings
from tendril.api.storage import Registry

from tendril.policy_file import PolicyFile


@pytest.fixture(autouse=True)
def no_gateway_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The developer's own TENDRIL_API_* settings must not change what a test sees."""
    for name in ApiSettings.model_fields:
        monkeypatch.delenv(f"TENDRIL_{name.upper()}", raising=False)


@pytest.fixture()
def learners() -> list[TrainingDispatcher]:
    """The dispatchers the apps of a test built, to steer them (the gate) and inspect them."""
    return []


@pytest.fixture()
def make_client(tmp_path: Path, learners: list[TrainingDispatcher]) -> Iterator:
    clients: list[TestClient] = []

    def make(**overrides) -> TestClient:
        def dispatcher(registry: Registry) -> TrainingDispatcher:
            learners.append(TrainingDispatcher(registry))
            return learners[-1]

        client = TestClient(create_app(api_settings(tmp_path, **overrides), dispatcher=dispatcher))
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
