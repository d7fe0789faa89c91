"""Runs: queued, handed to a learner that trains for real, progress, the policy it uploads, cancel, failure."""

import json
import time
from datetime import datetime

import pytest
from tests.helpers.gateway import AUTH, api_settings, train_policy
from fastapi.testclient import TestClient
from tendril.api.app import create_app
from tendril.api.schemas import RunRequest
from tendril.api.storage import Conflict, NotFound
from tendril.wire import BoundedRun, RunFields, TrainJob

RUN = {"scenario": "planar", "robots": ["tendril-1"], "iterations": 200, "seed": 3, "executions": 4}


def wait_for(client, run_id: str, statuses: set[str], timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run = client.get(f"/runs/{run_id}").json()
        if run["status"] in statuses:
            return run
        time.sleep(0.02)
    raise AssertionError(f"run {run_id} is still {run['status']} after {timeout} s")


def start(client, **fields) -> dict:
    reply = client.post("/runs", json={**RUN, **fields}, headers=AUTH)
    assert reply.status_code == 201, reply.text
    return reply.json()


def test_a_run_trains_reports_and_registers_its_policy(client):
    run = start(client)
    assert run["status"] in ("queued", "running") and run["progress"]["total"] == 200
    done = wait_for(client, run["id"], {"succeeded", "failed"})
    assert done["status"] == "succeeded", done["error"]
    assert done["progress"] == {"iteration": 200, "total": 200}
    # as instants: the JSON form drops a zero fraction, so the strings need not sort
    assert datetime.fromisoformat(done["started_at"]) <= datetime.fromisoformat(done["finished_at"])

    policy = client.get(f"/policies/{done['policy_id']}").json()["policy"]
    assert policy["provenance"]["run_id"] == run["id"]
    assert policy["provenance"]["seed"] == 3 and len(policy["executions"]) == 4
    assert len(policy["theta_history"]) == 201
    assert [r["id"] for r in client.get("/runs", params={"status": "succeeded"}).json()["runs"]] == [run["id"]]


def test_progress_is_visible_while_the_run_is_going(client, learners):
    learners[0].gate.clear()  # the learner stops at its first report
    run = start(client)
    running = wait_for(client, run["id"], {"running"})
    assert running["progress"] == {"iteration": 25, "total": 200}
    learners[0].gate.set()
    assert wait_for(client, run["id"], {"succeeded"})["progress"]["iteration"] == 200


def test_a_warm_start_alias_is_resolved_when_the_run_is_accepted(client):
    seed_policy = train_policy(seed=9, iterations=400)
    pid = client.post("/policies", content=seed_policy.model_dump_json(),
                      headers={**AUTH, "Content-Type": "application/json"}).json()["id"]
    client.put("/aliases/planar/production", json={"policy_id": pid}, headers=AUTH)
    run = start(client, warm_start="production")
    assert run["request"]["warm_start"] == pid
    done = wait_for(client, run["id"], {"succeeded", "failed"})
    history = client.get(f"/policies/{done['policy_id']}/theta").json()["theta_history"]
    assert history[0] == pytest.approx(list(seed_policy.theta))


def test_cancel_stops_the_run_and_its_late_reports_change_nothing(client, learners):
    learners[0].gate.clear()
    run = start(client)
    wait_for(client, run["id"], {"running"})
    cancelled = client.post(f"/runs/{run['id']}/cancel", headers=AUTH)
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    learners[0].gate.set()
    learners[0].threads[run["id"]].join(timeout=10)
    after = client.get(f"/runs/{run['id']}").json()
    assert after["status"] == "cancelled" and after["policy_id"] is None
    again = client.post(f"/runs/{run['id']}/cancel", headers=AUTH)
    assert again.status_code == 409 and "cancelled" in again.json()["detail"]
    assert client.post("/runs/nope/cancel", headers=AUTH).status_code == 404


def test_a_run_the_learner_cannot_do_fails_with_its_error(client):
    run = start(client, scenario="spatial")  # no feature table ships for it
    failed = wait_for(client, run["id"], {"failed", "succeeded"})
    assert failed["status"] == "failed"
    assert "no feature table is shipped for scenario 'spatial'" in failed["error"]


def test_an_upload_naming_a_run_links_nothing_and_finish_links_only_the_runs_own_policy(client, learners):
    learners[0].gate.clear()
    store = client.app.state.registry.runs
    run = start(client)
    wait_for(client, run["id"], {"running"})
    headers = {**AUTH, "Content-Type": "application/json"}
    own = client.post("/policies", content=train_policy(seed=5, run_id=run["id"]).model_dump_json(),
                      headers=headers).json()["id"]
    foreign = client.post("/policies", content=train_policy(seed=6, run_id="someone-else").model_dump_json(),
                          headers=headers).json()["id"]
    assert client.get(f"/runs/{run['id']}").json()["policy_id"] is None  # naming the run proves nothing
    with pytest.raises(Conflict, match="comes from run 'someone-else'"):
        store.finish(run["id"], foreign, None)
    assert client.get(f"/runs/{run['id']}").json()["status"] == "running"
    assert store.finish(run["id"], own, None) is True
    done = client.get(f"/runs/{run['id']}").json()
    assert done["status"] == "succeeded" and done["policy_id"] == own
    assert store.finish(run["id"], own, None) is False  # once finished, nothing links again
    learners[0].gate.set()


def test_a_run_records_the_learner_that_took_it_once(client, learners):
    learners[0].gate.clear()
    store = client.app.state.registry.runs
    run = start(client)
    assert store.get(run["id"]).learner is None
    assert store.assign_learner(run["id"], "learner-a") is True
    assert store.assign_learner(run["id"], "learner-b") is False  # the first acknowledgement holds
    assert store.get(run["id"]).learner == "learner-a"
    client.post(f"/runs/{run['id']}/cancel", headers=AUTH)
    learners[0].gate.set()
    other = start(client, iterations=20)
    wait_for(client, other["id"], {"succeeded"})
    assert store.assign_learner(other["id"], "learner-a") is False  # an ended run takes no learner
    with pytest.raises(NotFound):
        store.assign_learner("no-such-run", "learner-a")


def test_the_run_store_refuses_impossible_reports(client):
    store = client.app.state.registry.runs
    run = start(client, iterations=20)
    wait_for(client, run["id"], {"succeeded"})
    with pytest.raises(ValueError, match="0 <= iteration <= total"):
        store.report_progress(run["id"], 21, 20)
    assert store.report_progress(run["id"], 5, 20) is False  # finished: nothing changes
    assert store.finish(run["id"], None, "late error") is False
    assert client.get(f"/runs/{run['id']}").json()["status"] == "succeeded"
    with pytest.raises(NotFound):
        store.finish("no-such-run", None, None)


def test_without_a_learner_runs_are_refused(tmp_path):
    with TestClient(create_app(api_settings(tmp_path))) as bare:
        reply = bare.post("/runs", json=RUN, headers=AUTH)
        assert reply.status_code == 503 and "no learner attached" in reply.json()["detail"]
        assert bare.get("/runs").json() == {"runs": []}


def test_a_run_the_learner_refuses_is_created_failed(client):
    run = start(client, iterations=1_000_000, executions=3)  # within the gateway's budget, not this learner's
    assert run["status"] == "failed" and "at most 2000000 iterations x executions" in run["error"]


def test_a_run_over_the_work_budget_is_refused_before_it_exists(client):
    reply = client.post("/runs", json={**RUN, "iterations": 10_000_000, "executions": 10_000}, headers=AUTH)
    assert reply.status_code == 422
    assert "100000000000 steps; a run may take at most 10000000" in " ".join(reply.json()["errors"])
    assert client.post("/runs", json={**RUN, "iterations": 5_000_001, "executions": 2}, headers=AUTH).status_code == 422
    assert client.get("/runs").json() == {"runs": []}
    at_budget = start(client, iterations=10_000_000, executions=1)  # the bound itself is allowed
    assert at_budget["request"]["iterations"] == 10_000_000


def test_runs_stored_before_the_budget_still_read_back(client):
    registry = client.app.state.registry
    old = json.dumps({**RUN, "iterations": 10_000_000, "executions": 10_000, "warm_start": None,
                      "link_profile": "none"})
    with registry.db.transaction() as tx:  # as today's main stored such a run: refused by the learner, failed
        tx.execute("INSERT INTO runs (id, status, scenario, request, iteration, total, error, created_at) "
                   "VALUES ('old', 'failed', 'planar', ?, 0, 10000000, 'refused', '2025-01-01T00:00:00+00:00')",
                   (old,))
    reply = client.get("/runs/old")
    assert reply.status_code == 200 and reply.json()["request"]["executions"] == 10_000
    assert [r["id"] for r in client.get("/runs").json()["runs"]] == ["old"]


def test_the_request_and_the_job_share_one_definition_of_the_runs_fields():
    """RunRequest (POST /runs) and TrainJob (tendril/learner/jobs) both extend tendril.wire.BoundedRun: the
    fields they share are RunFields' own, bounds and checks included; each adds only what is its own."""
    assert issubclass(RunRequest, BoundedRun) and issubclass(TrainJob, BoundedRun)
    shared = set(RunFields.model_fields)
    assert shared == {"robots", "iterations", "seed", "executions", "link_profile"}
    request, job = RunRequest.model_json_schema()["properties"], TrainJob.model_json_schema()["properties"]
    assert {name: request[name] for name in shared} == {name: job[name] for name in shared}
    assert set(request) == shared | {"scenario", "warm_start"}  # the public field names, as they were
    assert set(job) == shared | {"run_id", "scenario", "theta0", "warm_start_from", "learner"}
    for model, extra in ((RunRequest, {"scenario": "planar"}), (TrainJob, {"run_id": "r1", "scenario": "planar"})):
        for bad, problem in (({"iterations": 10_000_000, "executions": 2}, "a run may take at most 10000000"),
                             ({"iterations": 1, "robots": ["a", "a"]}, "robot ids must be distinct"),
                             ({"iterations": 1, "link_profile": "mars"}, "unknown link profile 'mars'"),
                             ({"iterations": 1, "unknown": 1}, "Extra inputs are not permitted")):
            with pytest.raises(ValueError, match=problem):
                model(**extra, **bad)


def test_a_run_names_a_link_profile_or_leaves_the_links_alone(client):
    assert start(client)["request"]["link_profile"] is None  # null: the robots' links stay as they are
    assert start(client, link_profile="lan")["request"]["link_profile"] == "lan"
