"""Tokens on writes (and optionally reads), and bad input: always a clear 4xx, never a 500."""

import json

import pytest
from tests.helpers.gateway import AUTH, TOKEN
from tendril.api.settings import load_api_settings

from tendril.errors import InputError


def post_policy(client, body: str, headers=AUTH):
    return client.post("/policies", content=body, headers={**headers, "Content-Type": "application/json"})


def test_writes_need_the_right_token(client, policy_json):
    missing = post_policy(client, policy_json, headers={})
    assert missing.status_code == 401 and missing.headers["WWW-Authenticate"] == "Bearer"
    assert "Authorization: Bearer" in missing.json()["detail"]
    assert post_policy(client, policy_json, headers={"Authorization": "Bearer nope"}).status_code == 403
    assert post_policy(client, policy_json, headers={"Authorization": f"Basic {TOKEN}"}).status_code == 401
    assert client.put("/aliases/planar/prod", json={"policy_id": 1}).status_code == 401
    assert client.delete("/aliases/planar/prod").status_code == 401
    assert client.get("/policies").json() == {"policies": []}  # nothing was written
    assert post_policy(client, policy_json).status_code == 201


def test_without_a_token_writes_are_disabled_unless_insecure(make_client, policy_json):
    locked = make_client(api_token=None)
    reply = post_policy(locked, policy_json)
    assert reply.status_code == 503 and "TENDRIL_API_TOKEN" in reply.json()["detail"]
    assert locked.get("/health").json()["writes"] == "disabled"
    open_ = make_client(api_token=None, api_insecure=True)
    assert post_policy(open_, policy_json, headers={}).status_code == 201
    assert open_.get("/health").json()["writes"] == "insecure"


def test_reads_can_require_the_token(make_client, policy_json):
    client = make_client(api_read_token_required=True)
    pid = post_policy(client, policy_json).json()["id"]
    paths = ("/policies", f"/policies/{pid}", f"/policies/{pid}/download", "/deployments/planar/latest", "/runs", "/")
    for path in paths:
        assert client.get(path).status_code == 401, path
        assert client.get(path, headers=AUTH).status_code == 200, path
    assert client.get("/health").status_code == 200  # probes need no token


@pytest.mark.parametrize("mutate, expected", [
    (lambda d: d.update(theta=[1.0, 2.0]), "theta"),
    (lambda d: d["memory"].update(S_obj=[0.1] * 3), "one per state"),
    (lambda d: d["table"].update(percent=[[0.0] * 15] * 5), "6 rows"),
    (lambda d: d.update(lattice={**d["lattice"], "n_states": 16}), "16 states"),
    (lambda d: d.update(surprise=1), "surprise: Extra inputs are not permitted"),
    (lambda d: d["provenance"].pop("run_id"), "provenance.run_id: Field required"),
    (lambda d: d["scenario"].update(name="no spaces please"), "scenario.name"),
])
def test_invalid_policies_are_refused_with_the_field_named(client, policy_json, mutate, expected):
    data = json.loads(policy_json)
    mutate(data)
    reply = post_policy(client, json.dumps(data))
    assert reply.status_code == 422
    assert expected in reply.json()["detail"], reply.json()


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_refused(client, policy_json, literal):
    data = json.loads(policy_json)
    body = json.dumps(data).replace(json.dumps(data["theta"]), f"[{literal}, 0.0, 0.0]", 1)
    reply = post_policy(client, body)
    assert reply.status_code == 422
    assert "finite" in reply.json()["detail"], reply.json()


@pytest.mark.parametrize("body, status, expected", [
    ('{"theta": [1, 2, 3]', 422, "JSON decode error"),
    ("", 422, "Field required"),
    ("not json at all", 422, "JSON decode error"),
    ("[" * 100_000 + "]" * 100_000, 400, "error parsing the body"),  # too deep for the parser
])
def test_malformed_bodies_are_refused(client, body, status, expected):
    reply = post_policy(client, body)
    assert reply.status_code == status, reply.text
    assert expected in reply.json()["detail"]


def test_oversized_bodies_are_refused_by_length_and_by_stream(make_client, policy_json):
    client = make_client(api_max_body_bytes=4096)
    assert len(policy_json) > 4096
    declared = post_policy(client, policy_json)
    assert declared.status_code == 413 and "4096 bytes" in declared.json()["detail"]

    def chunks():  # no Content-Length: the limit must hold while the body streams in
        for start in range(0, len(policy_json), 1000):
            yield policy_json[start:start + 1000].encode()

    streamed = client.post("/policies", content=chunks(), headers={**AUTH, "Content-Type": "application/json"})
    assert streamed.status_code == 413
    assert client.get("/policies").json() == {"policies": []}


def test_run_requests_name_the_problem(client):
    reply = client.post("/runs", json={"scenario": "moon", "robots": ["tendril-1"], "iterations": 10}, headers=AUTH)
    assert reply.status_code == 422 and "unknown scenario 'moon'" in reply.json()["detail"]
    reply = client.post("/runs", json={"scenario": "planar", "robots": ["a b"], "iterations": 10}, headers=AUTH)
    assert reply.status_code == 422 and "robots.0" in reply.json()["detail"]
    reply = client.post("/runs", json={"scenario": "planar", "robots": ["t1"], "iterations": 10,
                                       "link_profile": "mars"}, headers=AUTH)
    assert reply.status_code == 422 and "unknown link profile 'mars'" in reply.json()["detail"]
    reply = client.post("/runs", json={"scenario": "planar", "robots": ["t1"], "iterations": 10, "warm_start": 42},
                        headers=AUTH)
    assert reply.status_code == 422 and "warm_start: no policy with id 42" in reply.json()["detail"]


def test_database_url_accepts_sqlite_and_postgresql_only(tmp_path, monkeypatch):
    monkeypatch.setenv("TENDRIL_DATABASE_URL", f"sqlite:///{tmp_path}/x.db")
    assert load_api_settings().db_path() == tmp_path / "x.db"
    monkeypatch.setenv("TENDRIL_DATABASE_URL", "postgresql://tendril:secret@db/registry")
    settings = load_api_settings()
    assert settings.registry_url().drivername == "postgresql+psycopg" and "secret" not in repr(settings)
    monkeypatch.setenv("TENDRIL_DATABASE_URL", "mysql://x/y")
    with pytest.raises(InputError, match="cannot be on mysql://"):
        load_api_settings()


def test_a_blank_token_counts_as_no_token(monkeypatch):
    monkeypatch.setenv("TENDRIL_API_TOKEN", "  ")
    assert load_api_settings().api_token is None


def test_a_body_not_declared_as_json_is_refused_as_such(client, policy_json):
    reply = client.post("/policies", content=policy_json, headers={**AUTH, "Content-Type": "text/plain"})
    assert reply.status_code == 415 and "application/json" in reply.json()["detail"]
