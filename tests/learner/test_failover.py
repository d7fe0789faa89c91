"""A learner SIGKILLed mid-run: another finishes the run from the checkpoint left with the gateway, to the
theta of an uninterrupted run, bit for bit; with no learner alive the run waits until one comes."""

import numpy as np
import pytest

from tendril.policy_file import PolicyFile
from tendril.processes import ProcessGroup
from tests.helpers.learner import train_policy
from tests.learner.test_exactly_once import Fleet

ITERATIONS, SEED = 1500, 11
RUN = {"robots": ["clear-1", "clear-2"], "iterations": ITERATIONS, "seed": SEED, "executions": 2}


def done_share(run: dict) -> float:
    return run["progress"]["iteration"] / run["progress"]["total"]


@pytest.fixture(scope="module")
def reference(session, planar_scenario, tmp_path_factory):
    """The run uninterrupted, on one robot (the robots a run uses change nothing of what it learns)."""
    return train_policy(session, planar_scenario, ["clear-1"], tmp_path_factory.mktemp("reference"), "reference",
                        iterations=ITERATIONS, seed=SEED, executions=2)


def same_policy(fleet: Fleet, run: dict, reference: PolicyFile) -> bool:
    policy = PolicyFile.model_validate_json(fleet.client.get(f"/policies/{run['policy_id']}/download").content)
    return (np.array_equal(policy.theta, reference.theta) and np.array_equal(policy.w, reference.w)
            and np.array_equal(policy.theta_history, reference.theta_history))


def test_a_run_survives_its_learners_to_the_theta_of_an_uninterrupted_run(endpoint, reference, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        fleet = Fleet(group, endpoint, tmp_path, ["first", "second"])
        run_id = fleet.post(**RUN)["id"]
        at_30 = fleet.wait(run_id, lambda run: run["status"] == "running" and done_share(run) >= 0.3)
        killed = at_30["learner"]
        fleet.learners[killed].kill()  # SIGKILL: its token goes with its connection; it writes nothing more
        survivor = ({"first", "second"} - {killed}).pop()

        taken = fleet.wait(run_id, lambda run: run["learner"] == survivor and done_share(run) >= 0.6)
        assert taken["status"] == "running", taken
        assert f"resuming from the checkpoint learner {killed} left" in fleet.log(survivor)
        fleet.learners[survivor].kill()  # now no learner is alive: the run waits, its robots kept

        waiting = fleet.wait(run_id, lambda run: run["status"] == "queued")
        assert (waiting["learner"], waiting["queued_reason"]) == (None, "no live learner")
        fleet.start_learner("third")
        done = fleet.finished(run_id)
        assert (done["status"], done["learner"], done["queued_reason"]) == ("succeeded", "third", None), done
        # theta, w and theta's whole history, bit for bit, as if nobody had died
        assert same_policy(fleet, done, reference)
    assert f"resuming from the checkpoint learner {survivor} left" in fleet.log("third")


def test_a_learner_stopped_cleanly_leaves_its_run_where_it_stood_for_another(endpoint, reference, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        fleet = Fleet(group, endpoint, tmp_path, ["leaving", "staying"], push_s=60.0)  # no push on the way
        run_id = fleet.post(**RUN)["id"]
        at_30 = fleet.wait(run_id, lambda run: run["status"] == "running" and done_share(run) >= 0.3)
        leaving = at_30["learner"]
        assert fleet.learners[leaving].stop() == 0  # SIGTERM: the checkpoint goes to the gateway, then the token
        staying = ({"leaving", "staying"} - {leaving}).pop()
        done = fleet.finished(run_id)
        assert (done["status"], done["learner"]) == ("succeeded", staying), done
        assert same_policy(fleet, done, reference)
    log = fleet.log(staying)
    seq = int(log.split(f"resuming from the checkpoint learner {leaving} left (seq ")[1].split(")")[0])
    assert seq >= 2  # the one at start, then the one on its way out, not only the first
