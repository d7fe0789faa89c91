"""Property-based fuzzing of the whole API from its own OpenAPI schema: no input may cause a 5xx."""

import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from tests.helpers.gateway import AUTH, TrainingDispatcher, api_settings, train_policy
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.python.asgi import get_client
from tendril.api.app import create_app

# schemathesis builds its tests from the schema at import time, so the app exists
# before any fixture; its database lives in a folder the fixture below removes.
DB_DIR = Path(tempfile.mkdtemp(prefix="tendril-fuzz-"))
APP = create_app(api_settings(DB_DIR), dispatcher=lambda registry: TrainingDispatcher(registry, max_work=20_000))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def session():
    """One running app for all cases (one lifespan), with policies 1 and 2 and planar's 'production' to find."""
    with get_client(APP) as client:
        for seed in (1, 2):
            client.post("/policies", data=train_policy(seed=seed).model_dump_json(),  # a requests session
                        headers={**AUTH, "Content-Type": "application/json"})
        client.put("/aliases/planar/production", json={"policy_id": 1}, headers=AUTH)
        yield client
    shutil.rmtree(DB_DIR, ignore_errors=True)


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_input_makes_a_server_error(case, session):
    case.call_and_validate(session=session, headers=AUTH, checks=[not_a_server_error])
