"""SIGKILLed learners and robot services recover to the result of an uninterrupted run."""

import json
import threading
import time

import numpy as np

from tendril.policy_file import PolicyFile
from tendril.processes import ProcessGroup, start_sim, tendril_command
from tests.helpers.learner import learn_across_a_robot_restart, train_policy

ITERATIONS = 1500


def train_cli(group, endpoint, runs_dir, out, robot, run="kill-me", name="train"):
    return group.start(name, tendril_command(
        "train", "--robot", robot, "--connect", endpoint, "--iterations", str(ITERATIONS), "--executions", "2",
        "--seed", "11", "--run", run, "--checkpoint-s", "0.05", "--runs-dir", str(runs_dir), "--out", str(out)))


def live_iterations(run_dir):
    try:
        live = json.loads((run_dir / "live.json").read_text())
    except (OSError, ValueError):
        return 0
    return max([v["agent"]["iteration"] for v in live.values()] or [0])


def test_sigkilled_learner_resumes_to_the_same_theta(endpoint, session, planar_scenario, tmp_path):
    reference = train_policy(session, planar_scenario, ["clear-1"], tmp_path, "reference", iterations=ITERATIONS,
                             seed=11)
    out = tmp_path / "policy.json"
    with ProcessGroup(tmp_path / "logs") as group:
        learner = train_cli(group, endpoint, tmp_path / "runs", out, "clear-2")
        deadline = time.monotonic() + 60
        while live_iterations(tmp_path / "runs" / "kill-me") < 300:
            assert time.monotonic() < deadline, "the learner made no progress"
            time.sleep(0.05)
        learner.kill()
        assert not out.exists()
        again = train_cli(group, endpoint, tmp_path / "runs", out, "clear-2", name="train-again")
        assert again.proc.wait(120) == 0, "\n".join(again.lines)
    resumed = PolicyFile.model_validate_json(out.read_text())
    assert json.loads((tmp_path / "runs" / "kill-me" / "incarnation.json").read_text())["incarnation"] == 1
    assert np.array_equal(resumed.theta, reference.theta) and np.array_equal(resumed.w, reference.w)


def test_learner_waits_for_a_sigkilled_robot_and_ends_the_same(endpoint, session, planar_scenario, tmp_path, caplog):
    reference = train_policy(session, planar_scenario, ["clear-1"], tmp_path, "ref", iterations=ITERATIONS, seed=5)
    with ProcessGroup(tmp_path / "logs") as group:
        robot = start_sim(group, endpoint, ["phoenix"], name="phoenix")
        result, progress = {}, []

        def learn():
            result["policy"] = train_policy(session, planar_scenario, ["phoenix"], tmp_path, "phoenix-run",
                                            iterations=ITERATIONS, seed=5,
                                            progress=lambda done, total: progress.append(done))

        assert learn_across_a_robot_restart(
            learn, progress, robot, 300, lambda: start_sim(group, endpoint, ["phoenix"], name="phoenix-again"), 120)
    assert any("phoenix is not answering" in r.message for r in caplog.records)
    assert np.array_equal(result["policy"].theta, reference.theta)
    assert np.array_equal(result["policy"].w, reference.w)


def test_another_run_moving_the_robot_mid_run_changes_nothing(endpoint, session, planar_scenario, tmp_path):
    """A robot takes steps only from the run that placed it; the learner resynchronises and goes on."""
    from tendril.robot_client import RobotClient

    reference = train_policy(session, planar_scenario, ["clear-1"], tmp_path, "undisturbed", iterations=600, seed=8)
    progress, result = [], {}
    learner = threading.Thread(target=lambda: result.update(policy=train_policy(
        session, planar_scenario, ["clear-2"], tmp_path, "disturbed", iterations=600, seed=8,
        progress=lambda done, total: progress.append(done))))
    learner.start()
    intruder = RobotClient(session, "clear-2")
    for _ in range(5):  # another run grabs the robot and moves it, again and again
        while not progress or progress[-1] < 100:
            time.sleep(0.01)
        intruder.goto(0)
        progress.clear()
    intruder.close()
    learner.join(120)
    assert np.array_equal(result["policy"].theta, reference.theta)
    assert np.array_equal(result["policy"].w, reference.w)


def test_a_robot_that_never_returns_fails_the_run_with_a_reason(endpoint, session, planar_scenario, tmp_path,
                                                              monkeypatch):
    import pytest

    from tendril.learner import remote

    monkeypatch.setattr(remote, "ROBOT_WAIT_S", 2.0)
    with ProcessGroup(tmp_path / "logs") as group:
        robot = start_sim(group, endpoint, ["brief"], name="brief")
        progress, errors = [], []

        def learn():
            try:
                train_policy(session, planar_scenario, ["brief"], tmp_path, "brief-run", iterations=100_000,
                             progress=lambda done, total: progress.append(done))
            except RuntimeError as exc:
                errors.append(str(exc))

        learner = threading.Thread(target=learn)
        learner.start()
        while not progress:
            time.sleep(0.02)
        robot.kill()
        learner.join(60)
    assert errors and "did not come back" in errors[0] and "resume" in errors[0]
    assert (tmp_path / "runs" / "brief-run" / "live.json").exists()
