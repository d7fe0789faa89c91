"""Runs end to end: the gateway hands a run to a learner over Zenoh; the policy comes back over REST."""

import subprocess
import time

import httpx
import pytest

from tendril.api.schemas import RunRequest
from tendril.api.storage import open_registry
from tendril.api.zenoh_dispatch import ZenohDispatcher
from tendril.processes import ProcessGroup, free_port, tendril_command
from tendril.wire import LEARNER_JOBS_KEY, JobAccepted, RunStatus, learner_status_key, parse_train_job
from tendril.zenoh_config import open_session

TOKEN = "test-token"


def wait_healthy(url, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.1)
    raise TimeoutError(f"{url} never became healthy")


@pytest.fixture()
def gateway(endpoint, tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp_path / "registry.db")}
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        wait_healthy(url)
        group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(tmp_path / "runs"),
                                               "--api-url", url), env=env, ready="tendril learner ready")
        yield httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10)


def finished(client, run_id, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = client.get(f"/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return run
        time.sleep(0.2)
    raise TimeoutError(f"run {run_id} still {run['status']}")


def test_a_run_posted_to_the_gateway_trains_and_registers_its_policy(gateway):
    response = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1", "clear-2"], "iterations": 300,
                                           "seed": 4, "executions": 2})
    assert response.status_code in (200, 201, 202), response.text
    run = finished(gateway, response.json()["id"])
    assert run["status"] == "succeeded", run
    latest = gateway.get("/deployments/planar/latest").json()  # what a robot fetches by alias
    assert latest["provenance"]["run_id"] == run["id"]
    table = gateway.get(f"/policies/{run['policy_id']}/table").json()
    assert table["actions"] == ["up", "stay", "down", "left", "stay", "right"] and len(table["percent"][0]) == 15

    # a second run warm-starts from the stored policy and names it in its provenance
    warm = gateway.post("/runs", json={"scenario": "planar", "iterations": 50, "seed": 5,
                                       "warm_start": run["policy_id"]})
    warm_run = finished(gateway, warm.json()["id"])
    assert warm_run["status"] == "succeeded", warm_run
    body = gateway.get(f"/policies/{warm_run['policy_id']}/download").json()
    assert body["provenance"]["warm_start_from"] == str(run["policy_id"])
    # no robots named: the learner found those serving planar
    assert set(body["provenance"]["robot"]) <= {"clear-1", "clear-2", "slow-1", "slow-2"}


def test_a_run_nobody_takes_fails_with_a_reason(endpoint, tmp_path):
    port = free_port()
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp_path / "r.db")}
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        url = f"http://127.0.0.1:{port}"
        wait_healthy(url)
        client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=20)
        run = client.post("/runs", json={"scenario": "planar", "robots": ["clear-1"], "iterations": 10}).json()
        assert run["status"] == "failed" and "no learner answered" in run["error"]


def test_deploy_fetches_a_policy_by_alias_and_reaches_the_goal(gateway, endpoint):
    run = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1"], "iterations": 800, "seed": 1}).json()
    assert finished(gateway, run["id"])["status"] == "succeeded"
    done = subprocess.run(tendril_command("deploy", "--policy", "latest", "--robot", "clear-2", "--start-state", "0",
                                          "--api-url", str(gateway.base_url), "--connect", endpoint),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.startswith("goal in view:") and "S1 -> " in done.stdout


def test_statuses_that_overtake_the_acknowledgement_still_count_and_only_the_learners(endpoint, tmp_path):
    """A learner that reports before its acknowledgement reaches the gateway loses nothing; a forger
    reporting in the same instant changes nothing."""
    session = open_session("client", connect=[endpoint])

    def fake_learner(query):  # reports first, then acknowledges: the order a fast run can produce
        job = parse_train_job(query.payload.to_bytes())
        for learner, state, error in (("quick-learner", "succeeded", None), ("forger", "failed", "forged")):
            status = RunStatus(run_id=job.run_id, learner=learner, status=state, iteration=10, total=10, error=error)
            session.put(learner_status_key(learner, job.run_id), status.to_json())
        query.reply(LEARNER_JOBS_KEY, JobAccepted(accepted=job.run_id, learner="quick-learner").to_json())

    jobs = session.declare_queryable(LEARNER_JOBS_KEY, fake_learner)
    registry = open_registry(tmp_path / "registry.db")
    dispatcher = ZenohDispatcher(registry, endpoint)
    try:
        run = registry.runs.create(RunRequest(scenario="planar", iterations=10))
        dispatcher.submit(RunRequest(scenario="planar", iterations=10), run.id)
        assert registry.runs.get(run.id).learner == "quick-learner"
        deadline = time.monotonic() + 10
        while registry.runs.get(run.id).status == "queued" and time.monotonic() < deadline:
            time.sleep(0.05)
        done = registry.runs.get(run.id)
        assert (done.status, done.error, done.iteration) == ("succeeded", None, 10)
    finally:
        dispatcher.close()
        jobs.undeclare()
        session.close()
        registry.close()
