"""Policy versions over REST: upload, idempotency, versions, download, table, theta, tags, aliases."""

import hashlib
import json

from tests.helpers.gateway import AUTH, train_policy


def upload(client, policy_or_json, expected=201):
    body = policy_or_json if isinstance(policy_or_json, str) else policy_or_json.model_dump_json()
    reply = client.post("/policies", content=body, headers={**AUTH, "Content-Type": "application/json"})
    assert reply.status_code == expected, reply.text
    return reply.json()


def test_upload_then_read_back_everything(client, policy, policy_json):
    created = upload(client, policy_json)
    assert created["version"] == 1 and created["created"] is True
    pid = created["id"]

    detail = client.get(f"/policies/{pid}").json()
    assert detail["policy"] == json.loads(policy.model_dump_json())
    assert detail["policy"]["provenance"]["run_id"] == "r1"
    assert (detail["scenario"], detail["robot"], detail["version"]) == ("planar", "tendril-1", 1)
    assert detail["aliases"] == ["latest"] and detail["tags"] == []

    download = client.get(f"/policies/{pid}/download")
    assert "sha256:" + hashlib.sha256(download.content).hexdigest() == created["checksum"] == detail["checksum"]
    assert json.loads(download.content) == detail["policy"]

    table = client.get(f"/policies/{pid}/table").json()
    assert table == policy.table.model_dump()
    assert len(table["percent"]) == 6 and all(len(row) == 15 for row in table["percent"])

    theta = client.get(f"/policies/{pid}/theta").json()
    assert theta["components"] == ["dI_avg", "dS_obj", "B"]
    assert len(theta["theta_history"]) == 301
    assert theta["theta_history"][-1] == list(policy.theta_history[-1])


def test_reuploading_the_same_policy_returns_the_stored_version(client, policy_json):
    first = upload(client, policy_json)
    again = upload(client, policy_json, expected=200)
    reordered = json.dumps(dict(reversed(list(json.loads(policy_json).items()))), indent=2)
    third = upload(client, reordered, expected=200)
    assert again == third == {**first, "created": False}
    assert len(client.get("/policies").json()["policies"]) == 1


def test_versions_count_per_scenario_and_robot(client):
    a1 = upload(client, train_policy(seed=1))
    a2 = upload(client, train_policy(seed=2))
    b1 = upload(client, train_policy(seed=3, robots=("tendril-2",)))
    both = upload(client, train_policy(seed=4, robots=("tendril-2", "tendril-1")))
    assert [p["version"] for p in (a1, a2, b1, both)] == [1, 2, 1, 1]
    assert client.get(f"/policies/{both['id']}").json()["robot"] == "tendril-1,tendril-2"

    listed = client.get("/policies", params={"robot": "tendril-2"}).json()["policies"]
    assert [p["id"] for p in listed] == [both["id"], b1["id"]]  # newest first
    assert client.get("/policies", params={"scenario": "spatial"}).json()["policies"] == []
    assert len(client.get("/policies", params={"scenario": "planar", "limit": 3}).json()["policies"]) == 3


def test_tags_are_added_listed_filtered_and_removed(client, policy_json):
    pid = upload(client, policy_json)["id"]
    reply = client.post(f"/policies/{pid}/tags", json={"tags": ["paper", "baseline"]}, headers=AUTH)
    assert reply.json() == {"tags": ["baseline", "paper"]}
    again = client.post(f"/policies/{pid}/tags", json={"tags": ["paper"]}, headers=AUTH)
    assert again.json()["tags"] == ["baseline", "paper"]
    assert [p["id"] for p in client.get("/policies", params={"tag": "paper"}).json()["policies"]] == [pid]
    assert client.delete(f"/policies/{pid}/tags/paper", headers=AUTH).json() == {"tags": ["baseline"]}
    assert client.get("/policies", params={"tag": "paper"}).json()["policies"] == []
    assert client.delete(f"/policies/{pid}/tags/paper", headers=AUTH).status_code == 404


def test_latest_moves_and_named_aliases_are_set_moved_and_deleted(client):
    first = upload(client, train_policy(seed=1))["id"]
    assert client.get("/scenarios/planar/policies/latest").json()["id"] == first
    second = upload(client, train_policy(seed=2, robots=("tendril-9",)))["id"]
    assert client.get("/scenarios/planar/policies/latest").json()["id"] == second
    assert client.get(f"/policies/{first}").json()["aliases"] == []

    assert client.put("/aliases/planar/production", json={"policy_id": first}, headers=AUTH).status_code == 200
    assert client.get("/scenarios/planar/policies/production").json()["id"] == first
    deployed = client.get("/deployments/planar/production")
    assert deployed.content == client.get(f"/policies/{first}/download").content
    assert deployed.headers["X-Policy-Id"] == str(first)

    client.put("/aliases/planar/production", json={"policy_id": second}, headers=AUTH)
    assert client.get(f"/policies/{second}").json()["aliases"] == ["latest", "production"]
    assert client.get("/scenarios/planar/aliases").json()["aliases"] == [
        {"scenario": "planar", "alias": "latest", "policy_id": second},
        {"scenario": "planar", "alias": "production", "policy_id": second}]

    assert client.delete("/aliases/planar/production", headers=AUTH).status_code == 204
    missing = client.get("/deployments/planar/production")
    assert missing.status_code == 404 and "production" in missing.json()["detail"]
    assert client.delete("/aliases/planar/production", headers=AUTH).status_code == 404


def test_aliases_refuse_latest_and_policies_of_another_scenario(client, policy):
    planar_id = upload(client, policy)["id"]
    lab = policy.model_copy(update={"scenario": policy.scenario.model_copy(update={"name": "lab"})})
    lab_id = upload(client, lab)["id"]
    assert client.get("/scenarios/lab/policies/latest").json()["id"] == lab_id

    reply = client.put("/aliases/planar/latest", json={"policy_id": planar_id}, headers=AUTH)
    assert reply.status_code == 409 and "latest" in reply.json()["detail"]
    reply = client.put("/aliases/planar/production", json={"policy_id": lab_id}, headers=AUTH)
    assert reply.status_code == 409 and "'lab'" in reply.json()["detail"]
    assert client.put("/aliases/planar/production", json={"policy_id": 999}, headers=AUTH).status_code == 404


def test_unknown_and_malformed_ids(client):
    assert client.get("/policies/7").status_code == 404
    assert client.get("/policies/7/download").json()["detail"] == "no policy with id 7"
    for bad in ("abc", "0", str(2**64), "-1"):
        assert client.get(f"/policies/{bad}").status_code == 422
    assert client.get("/scenarios/planar/policies/latest").status_code == 404
    assert client.get("/scenarios/planar/policies/7up").status_code == 422  # aliases start with a letter
