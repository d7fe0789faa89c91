"""Several learners behind one gateway: each run is started by exactly one of them, the least loaded."""

import json
import threading
import time

import httpx

from tendril.processes import ProcessGroup, free_port, start_api, start_learner
from tendril.wire import LEARNER_JOBS_KEY, TrainJob, learner_jobs_key, learner_status_key, parse_run_status

TOKEN, UPLOAD_TOKEN = "fleet-token", "fleet-upload-token"  # the learners hold the upload token only


class Fleet:
    """A gateway process and learner processes (each its own id and runs folder), over the test's router."""

    def __init__(self, group: ProcessGroup, endpoint: str, tmp_path, learners: list[str], push_s: float = 0.2):
        self.group, self.endpoint, self.tmp_path, self.push_s = group, endpoint, tmp_path, push_s
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        start_api(group, endpoint, port, env={"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_API_UPLOAD_TOKEN": UPLOAD_TOKEN,
                                              "TENDRIL_DB": str(tmp_path / "registry.db")})
        self.client = httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=20)
        deadline = time.monotonic() + 30
        while not self._healthy():
            assert time.monotonic() < deadline, "the gateway never answered /health"
            time.sleep(0.1)
        self.learners = {name: self.start_learner(name) for name in learners}

    def start_learner(self, name: str):
        return start_learner(self.group, self.endpoint, self.tmp_path / f"runs-{name}", api_url=self.url, name=name,
                             env={"TENDRIL_LEARNER_ID": name, "TENDRIL_API_TOKEN": UPLOAD_TOKEN,
                                  "TENDRIL_CHECKPOINT_PUSH_S": str(self.push_s)})

    def log(self, name: str) -> str:
        return (self.tmp_path / "logs" / f"{name}.log").read_text()

    def wait_log(self, name: str, text: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.log(name):
            assert time.monotonic() < deadline, f"{name} never logged {text!r}"
            time.sleep(0.1)

    def post(self, **run) -> dict:
        reply = self.client.post("/runs", json={"scenario": "planar", **run})
        assert reply.status_code == 201, reply.text
        return reply.json()

    def wait(self, run_id: str, until, timeout_s: float = 90.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            run = self.client.get(f"/runs/{run_id}").json()
            if until(run):
                return run
            assert time.monotonic() < deadline, run
            time.sleep(0.05)

    def finished(self, run_id: str, timeout_s: float = 90.0) -> dict:
        return self.wait(run_id, lambda run: run["status"] not in ("queued", "running", "interrupted", "stale"),
                         timeout_s)

    def _healthy(self) -> bool:
        try:
            return self.client.get("/health").status_code == 200
        except httpx.HTTPError:
            return False


class Statuses:
    """Every status any learner puts on its own (the gateway's) key, for one test."""

    def __init__(self, session):
        self.seen, self._lock = [], threading.Lock()
        self._subscriber = session.declare_subscriber(learner_status_key("*", "*"), self._on)

    def _on(self, sample):
        with self._lock:
            self.seen.append(parse_run_status(sample.payload.to_bytes()))

    def senders(self, run_id: str) -> set[str]:
        with self._lock:
            return {s.learner for s in self.seen if s.run_id == run_id}

    def close(self):
        self._subscriber.undeclare()


def test_a_run_posted_with_two_learners_up_is_started_by_exactly_one(endpoint, session, tmp_path):
    statuses = Statuses(session)
    try:
        with ProcessGroup(tmp_path / "logs") as group:
            fleet = Fleet(group, endpoint, tmp_path, ["alpha", "beta"])
            run = fleet.post(robots=["clear-1"], iterations=300, seed=3)
            done = fleet.finished(run["id"])
            assert done["status"] == "succeeded", done
            taker = done["learner"]
            other = ({"alpha", "beta"} - {taker}).pop()
            assert taker in ("alpha", "beta")
            assert statuses.senders(run["id"]) == {taker}  # its reports come from one learner
            assert f"run {run['id']} finished" in fleet.log(taker)
            assert run["id"] not in fleet.log(other)  # the other's log says nothing of it
            policy = fleet.client.get(f"/policies/{done['policy_id']}").json()["policy"]
            assert policy["provenance"]["run_id"] == run["id"] and policy["provenance"]["robot"] == ["clear-1"]

            # a job assigned to one learner: refused by the other on its own key, left unanswered by it on
            # the shared key (which both hear), taken by the assignee alone
            job = TrainJob(run_id="for-beta", scenario="planar", robots=["clear-2"], iterations=5, learner="beta")
            refused = list(session.get(learner_jobs_key("alpha"), payload=job.to_json(), timeout=5.0))
            assert [json.loads(r.err.payload.to_bytes()) for r in refused] == [
                {"error": "run for-beta is assigned to learner beta, not to alpha"}]
            shared = list(session.get(LEARNER_JOBS_KEY, payload=job.to_json(), timeout=2.0))
            assert [json.loads(r.ok.payload.to_bytes()) for r in shared] == [{"accepted": "for-beta", "learner": "beta"}]
            fleet.wait_log("beta", "run for-beta finished")
            assert "for-beta" not in fleet.log("alpha")
    finally:
        statuses.close()


def test_runs_go_to_the_least_loaded_live_learner(endpoint, session, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        fleet = Fleet(group, endpoint, tmp_path, ["gamma", "delta"])
        long_runs = [fleet.post(robots=[robot], iterations=200_000, seed=1) for robot in ("clear-1", "clear-2")]
        try:
            started = [fleet.wait(run["id"], lambda r: r["status"] == "running") for run in long_runs]
            assert {run["learner"] for run in started} == {"gamma", "delta"}  # one each, not both on one
        finally:
            for run in long_runs:
                fleet.client.post(f"/runs/{run['id']}/cancel")
        for run in long_runs:
            assert fleet.finished(run["id"])["status"] == "cancelled"
