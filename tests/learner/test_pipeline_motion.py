"""With the motion model on, the pipeline still learns what the offline trainer learns, bit for bit.

The robot service (its own process) draws each move's outcome from the step key the learner sends;
the offline trainer's MotionEnv draws the same, so the learner's transitions s -> s' (the reported
s', failed and slipped moves included) are the same on both sides.
"""

import json

import numpy as np
import pytest

from tendril.core.motion import MotionEnv
from tendril.core.vectorized import train_vectorized
from tendril.experiments.pipeline import records_theta, run_remote
from tendril.files import load_scenario
from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.zenoh_config import open_session
from tests.helpers.learner import learn_across_a_robot_restart

from .test_pipeline_equals_offline import rendered_env

ROBOTS = ["shaky-1", "shaky-2"]
MOTION = {"fail_probability": 0.2, "slip_probability": 0.2, "duration_s": 0.002, "seed": 13}


@pytest.fixture(scope="module")
def shaky(tmp_path_factory):
    """A router and a robot service whose planar robots miss and slip moves, and a learner session."""
    folder = tmp_path_factory.mktemp("shaky")
    data = json.loads(load_scenario("planar").model_dump_json())
    scenario_file = folder / "planar-shaky.json"
    scenario_file.write_text(json.dumps({**data, "name": "planar-shaky", "motion": MOTION}))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup(folder / "logs") as group:
        start_router(group, endpoint)
        start_sim(group, endpoint, ROBOTS, str(scenario_file))
        session = open_session("client", connect=[endpoint])
        yield session, load_scenario(scenario_file), group, endpoint, scenario_file
        session.close()


def test_pipeline_and_offline_agree_bit_for_bit_with_failed_and_slipped_moves(shaky, tmp_path):
    session, scenario, *_ = shaky
    lattice = scenario.lattice()
    starts, seed, steps = [0, 7, 14], 5, 300
    records = run_remote(session, scenario, ROBOTS, starts, seed, steps, "shaky", runs_dir=tmp_path)
    final, history = records_theta(records)
    env = MotionEnv(rendered_env(scenario), scenario.motion, seed, range(len(starts)))
    offline = train_vectorized(lattice, env, scenario.learning, seed, starts, iterations=steps)
    assert env.outcomes["failed"] > 20 and env.outcomes["slipped"] > 20  # the model was really at work
    assert np.array_equal(final, offline.theta)
    assert np.array_equal(np.array([r.final.w for r in records]), offline.w)
    assert np.array_equal(history, offline.theta_history)
    assert [r.final.state for r in records] == offline.states.tolist()


def test_a_robot_killed_mid_run_comes_back_and_the_run_ends_as_offline(shaky, tmp_path, caplog):
    """The restarted robot draws nothing from its own stream: the step keys fix every outcome."""
    session, scenario, group, endpoint, scenario_file = shaky
    seed, steps, progress, result = 9, 600, [], {}
    robot = start_sim(group, endpoint, ["shaky-phoenix"], str(scenario_file), name="phoenix")

    def learn():
        result["records"] = run_remote(session, scenario, ["shaky-phoenix"], [4], seed, steps, "phoenix",
                                       runs_dir=tmp_path, progress=lambda done, total: progress.append(done))

    restart = lambda: start_sim(group, endpoint, ["shaky-phoenix"], str(scenario_file), name="phoenix-again")  # noqa: E731
    assert learn_across_a_robot_restart(learn, progress, robot, 200, restart, 180) and "records" in result
    assert any("shaky-phoenix is not answering" in r.message for r in caplog.records)  # it was really away
    env = MotionEnv(rendered_env(scenario), scenario.motion, seed, [0])
    offline = train_vectorized(scenario.lattice(), env, scenario.learning, seed, [4], iterations=steps)
    assert np.array_equal(records_theta(result["records"])[1], offline.theta_history)
