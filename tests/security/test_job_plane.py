"""The learner's job plane under attack, against real processes: router, robot, gateway, learner.

What is checked is what someone on the network meets (docs/protocol.md, "The
learner's job plane"): a job's scenario is a built-in's name or a scenario the
job carries, never a path the learner opens; a job's work is bounded; and the
gateway takes a run's statuses only from the learner that acknowledged it, so
forged statuses neither finish a run with a foreign policy nor fail it with an
attacker's text. The access control that keeps non-learners from publishing
statuses at all is tested with the Zenoh configuration, not here.
"""

import json
import os
import threading
import time

import httpx
import pytest

from tendril.core.scenario import Scenario
from tendril.files import load_builtin_scenario
from tendril.policy_file import PolicyFile
from tendril.processes import ProcessGroup, free_port, start_router, start_sim, tendril_command
from tendril.wire import (
    LEARNER_JOBS_KEY,
    RunStatus,
    TrainJob,
    learner_status_key,
    parse_job_accepted,
    run_status_key,
)
from tendril.zenoh_config import open_session

ROBOT = "plane-1"
LEARNER = "true-learner"
TOKEN = "job-plane-token"


class Plane:
    """The running pipeline: the gateway's REST client, a Zenoh session, the learner's runs folder and log."""

    def __init__(self, api: httpx.Client, session, runs, gateway_log, learner_pid: int):
        self.api, self.session, self.runs, self.gateway_log, self.learner_pid = (api, session, runs, gateway_log,
                                                                                  learner_pid)

    def submit(self, job: dict) -> list:
        return list(self.session.get(LEARNER_JOBS_KEY, payload=json.dumps(job).encode(), timeout=10.0))

    def run(self, run_id: str) -> dict:
        return self.api.get(f"/runs/{run_id}").json()

    def wait_run(self, run_id: str, statuses: set[str], timeout_s: float = 120.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            run = self.run(run_id)
            if run["status"] in statuses:
                return run
            time.sleep(0.05)
        raise TimeoutError(f"run {run_id} still {run['status']} after {timeout_s} s")


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    endpoint, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    url = f"http://127.0.0.1:{port}"
    data = tmp_path_factory.mktemp("plane")
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(data / "registry.db")}
    with ProcessGroup(data / "logs") as group:
        start_router(group, endpoint)
        start_sim(group, endpoint, [ROBOT])
        gateway = group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        learner = group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir",
                                                         str(data / "runs"), "--api-url", url),
                              env={**env, "TENDRIL_LEARNER_ID": LEARNER}, ready="tendril learner ready")
        session = open_session("client", connect=[endpoint])
        # the gateway prints no ready line: connecting is retried (with back-off, some 30 s in all) until it listens
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10,
                          transport=httpx.HTTPTransport(retries=7)) as api:
            yield Plane(api, session, data / "runs", gateway.lines, learner.proc.pid)
        session.close()


def forge(session, run_id: str, **fields) -> None:
    """Put a status as another learner would, three times on its own key (a flood logs once), and once
    claiming the real learner's name on the forger's key and once on the watchers' key."""
    status = RunStatus(run_id=run_id, learner="evil-learner", iteration=1, total=1, **fields).to_json()
    for _ in range(3):
        session.put(learner_status_key("evil-learner", run_id), status)
    posing = RunStatus(run_id=run_id, learner="true-learner", iteration=1, total=1, **fields).to_json()
    session.put(learner_status_key("evil-learner", run_id), posing)  # the key names who speaks
    session.put(run_status_key(run_id), posing)  # the gateway does not listen there


def ignored_lines(plane: Plane, run_id: str) -> list[str]:
    return [line for line in list(plane.gateway_log) if f"ignoring statuses for run {run_id} " in line]


def test_forged_statuses_change_no_run_and_the_real_learners_still_do(plane):
    first = plane.api.post("/runs", json={"scenario": "planar", "robots": [ROBOT], "iterations": 30}).json()
    foreign_policy = plane.wait_run(first["id"], {"succeeded", "failed"})["policy_id"]
    assert foreign_policy is not None  # a stored policy an attacker could name

    run = plane.api.post("/runs", json={"scenario": "planar", "robots": [ROBOT], "iterations": 1500}).json()
    running = plane.wait_run(run["id"], {"running", "succeeded", "failed"})
    assert running["status"] == "running", running
    forge(plane.session, run["id"], status="succeeded", policy_id=foreign_policy)
    forge(plane.session, run["id"], status="failed", error="attacker text")
    old_format = json.dumps({"run_id": run["id"], "status": "failed", "iteration": 0, "total": 1, "error": "x"})
    plane.session.put(learner_status_key("evil-learner", run["id"]), old_format.encode())  # no learner: not a status
    deadline = time.monotonic() + 10
    while not ignored_lines(plane, run["id"]) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # the rest of the forgeries have arrived too
    during = plane.run(run["id"])
    assert during["status"] == "running" and during["policy_id"] is None and during["error"] is None

    done = plane.wait_run(run["id"], {"succeeded", "failed", "cancelled"})
    assert done["status"] == "succeeded" and done["error"] is None, done
    assert done["policy_id"] not in (None, foreign_policy)
    assert done["progress"] == {"iteration": 1500, "total": 1500}
    policy = plane.api.get(f"/policies/{done['policy_id']}").json()["policy"]
    assert policy["provenance"]["run_id"] == run["id"]
    lines = ignored_lines(plane, run["id"])
    assert len(lines) == 1 and "from learner evil-learner: true-learner acknowledged it" in lines[0]


@pytest.mark.parametrize("name", ["/etc/passwd", "/dev/zero", "../x.json", "planar.json", "FIFO", "FILE"])
def test_a_job_naming_a_path_is_refused_and_nothing_is_read(plane, tmp_path, name):
    fifo, valid = tmp_path / "scenario.fifo", tmp_path / "planar.json"
    os.mkfifo(fifo)  # opening it to read blocks until a writer comes: a learner that opened it would never answer
    valid.write_text(load_builtin_scenario("planar").model_dump_json())  # what today's main would train on
    scenario = {"FIFO": str(fifo), "FILE": str(valid)}.get(name, name)
    run_id = "path-" + "".join(c if c.isalnum() else "-" for c in name)
    before = open(f"/proc/{plane.learner_pid}/status").read()
    replies = plane.submit({"run_id": run_id, "scenario": scenario, "robots": [ROBOT], "iterations": 10})
    assert len(replies) == 1 and replies[0].err is not None
    error = json.loads(replies[0].err.payload.to_bytes())["error"]
    assert error.startswith(f"bad training job: scenario.builtin: {scenario!r} is not a built-in")
    assert error.endswith("a job names a built-in or carries the scenario itself, never a file")
    assert not (plane.runs / run_id).exists()
    assert peak_rss_mb(before) + 100 > peak_rss_mb(open(f"/proc/{plane.learner_pid}/status").read())


def peak_rss_mb(status: str) -> float:
    """VmHWM of a /proc/<pid>/status text, in MB: /dev/zero read would raise it by gigabytes."""
    return next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmHWM:")) / 1024


def test_a_job_over_the_work_budget_is_refused(plane):
    replies = plane.submit({"run_id": "too-much", "scenario": "planar", "robots": [ROBOT],
                            "iterations": 10_000_000, "executions": 10_000})
    error = json.loads(replies[0].err.payload.to_bytes())["error"]
    assert "10000000 iterations x 10000 executions are 100000000000 steps; a run may take at most 10000000" in error
    assert not (plane.runs / "too-much").exists()


def test_a_job_carrying_its_scenario_is_accepted_and_trains(plane):
    planar = load_builtin_scenario("planar").model_dump()
    carried = Scenario.model_validate({**planar, "name": "planar-carried", "learning": {**planar["learning"],
                                                                                       "alpha": 0.25}})
    job = TrainJob(run_id="carried-1", scenario=carried, robots=[ROBOT], iterations=60, seed=1)
    seen, done = [], threading.Event()

    def on_status(sample):
        seen.append(RunStatus.model_validate_json(sample.payload.to_bytes()))
        if seen[-1].status != "running":
            done.set()

    watcher = plane.session.declare_subscriber(run_status_key(job.run_id), on_status)
    replies = list(plane.session.get(LEARNER_JOBS_KEY, payload=job.to_json(), timeout=10.0))
    assert parse_job_accepted(replies[0].ok.payload.to_bytes()).model_dump() == {"accepted": "carried-1",
                                                                                  "learner": LEARNER}
    assert done.wait(60)
    watcher.undeclare()
    assert seen[-1].status == "succeeded" and {s.learner for s in seen} == {LEARNER}
    policy = PolicyFile.model_validate_json((plane.runs / "carried-1" / "policy.json").read_text())
    assert policy.scenario.name == "planar-carried" and policy.provenance.alpha == 0.25
    stored = plane.api.get("/policies", params={"scenario": "planar-carried"}).json()["policies"]
    assert [p["run_id"] for p in stored] == ["carried-1"]
