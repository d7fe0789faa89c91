"""`tendril learner` takes jobs over Zenoh, reports progress, and saves the policy."""

import json
import threading
import time

import pytest

from tendril.policy_file import PolicyFile
from tendril.processes import ProcessGroup, tendril_command
from tendril.wire import LEARNER_JOBS_KEY, RunStatus, TrainJob, run_cancel_key, run_status_key

LEARNER_ID = "job-learner"


@pytest.fixture()
def learner(endpoint, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(tmp_path / "runs")),
                    env={"TENDRIL_LEARNER_ID": LEARNER_ID}, ready="tendril learner ready")
        yield tmp_path / "runs"


def submit(session, payload: bytes) -> list:
    return list(session.get(LEARNER_JOBS_KEY, payload=payload, timeout=5.0))


def watch(session, run_id):
    seen, done = [], threading.Event()

    def on_status(sample):
        status = RunStatus.model_validate_json(sample.payload.to_bytes())
        seen.append(status)
        if status.status not in ("running", "interrupted"):  # interrupted: it resumes when the learner is back
            done.set()

    return seen, done, session.declare_subscriber(run_status_key(run_id), on_status)


def test_a_job_runs_to_a_policy_with_progress(session, learner):
    job = TrainJob(run_id="job-1", scenario="planar", robots=["clear-1"], iterations=400, seed=2, executions=2)
    seen, done, sub = watch(session, job.run_id)
    replies = submit(session, job.to_json())
    assert json.loads(replies[0].ok.payload.to_bytes()) == {"accepted": "job-1", "learner": LEARNER_ID}
    assert done.wait(60)
    sub.undeclare()
    assert seen[-1].status == "succeeded" and seen[-1].iteration == seen[-1].total == 800
    assert {s.learner for s in seen} == {LEARNER_ID}  # every status names who sends it
    assert any(s.status == "running" for s in seen)
    policy = PolicyFile.model_validate_json((learner / "job-1" / "policy.json").read_text())
    assert policy.provenance.run_id == "job-1" and policy.provenance.executions == 2
    seen = {name for name, s in zip(policy.table.states, policy.memory.S_obj) if s is not None}
    assert set(policy.thumbnails) == seen  # the robot's view of every state the learner saw
    # a run that ends well is a routine event: logged, and at INFO, not as a warning
    lines = [line for line in (learner.parent / "logs" / "learner.log").read_text().splitlines() if "job-1" in line]
    assert any("INFO: run job-1 finished" in line for line in lines), lines
    assert not any("WARNING" in line for line in lines), lines


def test_bad_jobs_are_refused_and_the_learner_keeps_serving(session, learner):
    for payload in (b"", b"{", b'{"run_id": "x"}', b'{"run_id": "y", "scenario": "nope", "iterations": 1}'):
        replies = submit(session, payload)
        assert replies and replies[0].err is not None
        assert "error" in json.loads(replies[0].err.payload.to_bytes())
    job = TrainJob(run_id="job-2", scenario="planar", robots=["clear-2"], iterations=50)
    seen, done, sub = watch(session, job.run_id)
    assert submit(session, job.to_json())[0].ok is not None
    assert done.wait(60) and seen[-1].status == "succeeded"
    sub.undeclare()


def test_a_run_can_be_cancelled(session, learner):
    job = TrainJob(run_id="job-3", scenario="planar", robots=["clear-1"], iterations=100_000)
    seen, done, sub = watch(session, job.run_id)
    submit(session, job.to_json())
    while not seen:
        time.sleep(0.05)
    session.put(run_cancel_key(job.run_id), b"")
    assert done.wait(30)
    sub.undeclare()
    assert seen[-1].status == "cancelled"


def test_a_stopped_learner_resumes_its_run_when_started_again(session, endpoint, tmp_path):
    runs = tmp_path / "runs"
    argv = tendril_command("learner", "--connect", endpoint, "--runs-dir", str(runs))
    job = TrainJob(run_id="job-4", scenario="planar", robots=["clear-2"], iterations=3000, seed=6)
    seen, done, sub = watch(session, job.run_id)
    with ProcessGroup(tmp_path / "logs") as group:
        first = group.start("learner", argv, ready="tendril learner ready")
        submit(session, job.to_json())
        while not seen or seen[-1].iteration < 500:
            time.sleep(0.05)
        assert first.stop() == 0  # SIGTERM: a clean stop
        assert (runs / "job-4" / "job.json").exists() and not done.is_set()
        assert seen[-1].status == "interrupted" and seen[-1].iteration >= 500  # said so on its way out
        group.start("learner-again", argv, ready="tendril learner ready")
        assert done.wait(90)
    sub.undeclare()
    assert seen[-1].status == "succeeded"
    assert json.loads((runs / "job-4" / "incarnation.json").read_text())["incarnation"] == 1
