"""Two gateway processes on one PostgreSQL server: concurrent uploads through both are numbered 1..N without
gap or duplicate, and what one writes (a policy, an alias, a tag) the other serves at once."""

import threading
from contextlib import ExitStack

import httpx
import pytest
from tests.helpers.gateway import AUTH, free_port, gateway_process

UPLOADS_EACH = 15
STARTUP_S = 180  # a gateway imports for seconds, far longer on a loaded machine
JSON = {**AUTH, "Content-Type": "application/json"}


@pytest.fixture(scope="module")
def two_gateways(postgres):
    """Base URLs of two `tendril api` processes over one fresh database of the session's server (one pair for
    the module: a gateway takes seconds to start; the tests keep to robots of their own)."""
    name = postgres.create_database()
    ports = [free_port(), free_port()]
    try:
        with pytest.MonkeyPatch.context() as env, ExitStack() as stack:
            env.setenv("TENDRIL_API_MAX_UPLOADS", str(UPLOADS_EACH))  # all 15 of a gateway's uploads are let in
            for port in ports:
                stack.enter_context(gateway_process(postgres.url(name), port, timeout=STARTUP_S))
            yield [f"http://127.0.0.1:{port}" for port in ports]
    finally:
        postgres.drop_database(name)


def on_robot(policy, robot: str, i: int) -> str:
    """A distinct real policy (its own checksum), trained on ``robot`` as far as the registry can tell."""
    provenance = policy.provenance.model_copy(update={"run_id": f"{robot}-run-{i}", "robot": [robot]})
    return policy.model_copy(update={"provenance": provenance}).model_dump_json()


def test_concurrent_uploads_through_two_gateways_get_versions_without_gap(two_gateways, policy):
    start = threading.Barrier(2 * UPLOADS_EACH)
    replies: list[httpx.Response] = []
    lock = threading.Lock()

    def upload(base: str, i: int) -> None:
        body = on_robot(policy, "tendril-1", i)
        with httpx.Client(base_url=base, timeout=60) as http:
            start.wait()
            reply = http.post("/policies", content=body, headers=JSON)
        with lock:
            replies.append(reply)

    threads = [threading.Thread(target=upload, args=(two_gateways[i % 2], i)) for i in range(2 * UPLOADS_EACH)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert [r.status_code for r in replies] == [201] * (2 * UPLOADS_EACH), [r.text for r in replies if r.is_error]
    assert sorted(r.json()["version"] for r in replies) == list(range(1, 2 * UPLOADS_EACH + 1))
    assert len({r.json()["id"] for r in replies}) == 2 * UPLOADS_EACH
    # both gateways list the same 30, and an identical upload through either returns the stored one
    for base in two_gateways:
        listed = httpx.get(f"{base}/policies", params={"limit": 100, "robot": "tendril-1"}).json()["policies"]
        assert sorted(p["version"] for p in listed) == list(range(1, 2 * UPLOADS_EACH + 1))
        again = httpx.post(f"{base}/policies", content=on_robot(policy, "tendril-1", 7), headers=JSON)
        assert again.status_code == 200 and again.json()["created"] is False


def test_what_one_gateway_writes_the_other_serves_at_once(two_gateways, policy):
    one, other = (httpx.Client(base_url=base, timeout=30) for base in two_gateways)
    with one, other:
        first = one.post("/policies", content=on_robot(policy, "tendril-9", 1), headers=JSON).json()
        assert other.get(f"/policies/{first['id']}").json()["aliases"] == ["latest"]  # cached labels, on the other
        second = one.post("/policies", content=on_robot(policy, "tendril-9", 2), headers=JSON).json()
        served = other.get(f"/policies/{second['id']}")
        assert served.status_code == 200 and served.json()["checksum"] == second["checksum"]
        assert other.get(f"/policies/{first['id']}").json()["aliases"] == []  # "latest" moved on
        assert one.put("/aliases/planar/production", json={"policy_id": first["id"]}, headers=AUTH).is_success
        assert other.get("/scenarios/planar/policies/production").json()["id"] == first["id"]
        assert other.get(f"/policies/{first['id']}").json()["aliases"] == ["production"]
        assert one.put("/aliases/planar/production", json={"policy_id": second["id"]}, headers=AUTH).is_success
        assert other.get("/scenarios/planar/policies/production").json()["id"] == second["id"]  # moved at once
        assert other.get(f"/policies/{second['id']}").json()["aliases"] == ["latest", "production"]
        assert one.post(f"/policies/{second['id']}/tags", json={"tags": ["field-tested"]}, headers=AUTH).is_success
        assert other.get(f"/policies/{second['id']}").json()["tags"] == ["field-tested"]
        assert one.delete("/aliases/planar/production", headers=AUTH).status_code == 204
        assert other.get("/scenarios/planar/policies/production").status_code == 404
