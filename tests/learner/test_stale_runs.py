"""A learner killed mid-run: the gateway puts the run back in the queue when its token goes (or marks it stale
after its timeout, whichever it sees first); a learner back resumes it."""

import time

import httpx

from tendril.processes import ProcessGroup, free_port, tendril_command

TOKEN = "test-token"


def status_becomes(client, run_id, wanted, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = client.get(f"/runs/{run_id}").json()
        if run["status"] in ((wanted,) if isinstance(wanted, str) else wanted):
            return run
        time.sleep(0.2)
    raise TimeoutError(f"run {run_id} is {run['status']}, not {wanted}")


def test_a_run_whose_learner_died_goes_stale_and_runs_again_when_a_learner_resumes_it(endpoint, tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp_path / "registry.db"), "TENDRIL_API_RUN_STALE_S": "2"}
    learner = tendril_command("learner", "--connect", endpoint, "--runs-dir", str(tmp_path / "runs"), "--api-url", url)
    with ProcessGroup(tmp_path / "logs") as group, httpx.Client(
            base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10) as client:
        group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        deadline = time.monotonic() + 30
        while True:
            try:
                if client.get("/health").status_code == 200:
                    break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "the gateway never came up"
                time.sleep(0.1)
        first = group.start("learner", learner, env=env, ready="tendril learner ready")
        run_id = client.post("/runs", json={"scenario": "planar", "robots": ["clear-1"], "iterations": 200_000,
                                            "seed": 1, "executions": 1}).json()["id"]
        status_becomes(client, run_id, "running")
        first.kill()  # as a crash would: no word to the gateway
        # its token's end moves it back to the queue (no other learner is alive) after DEPARTURE_GRACE_S, 1 s,
        # which comes before the 2 s of silence that make it stale: either way it waits with its progress
        left = status_becomes(client, run_id, ("stale", "queued"), timeout_s=20)
        assert left["progress"]["iteration"] > 0
        assert left["status"] == "stale" or left["queued_reason"] == "no live learner", left
        group.start("learner-again", learner, env=env, ready="tendril learner ready")
        status_becomes(client, run_id, "running")  # resumed from its checkpoint, the gateway hears it again
        assert client.post(f"/runs/{run_id}/cancel").status_code == 200
        status_becomes(client, run_id, "cancelled")
