"""The centring feature through the pipeline: the robot measures C, the learner learns the offline bits.

A robot service serving planar-centring (whose learning.features name dC) joins the router of
conftest.py; its replies carry centre_distance. The planar robots there send none.
"""

import numpy as np
import pytest
from pydantic import ValidationError

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.vectorized import train_vectorized
from tendril.experiments.pipeline import records_theta, run_remote
from tendril.files import load_scenario
from tendril.processes import ProcessGroup, start_sim
from tendril.robot_sim.views import rendered_feature_table
from tendril.wire import ReplyMeta, RunStatus, TrainJob

CENTRING_ROBOTS = ["centring-1", "centring-2"]


@pytest.fixture(scope="module")
def centring_robots(endpoint, tmp_path_factory):
    with ProcessGroup(tmp_path_factory.mktemp("centring-logs")) as group:
        start_sim(group, endpoint, CENTRING_ROBOTS, "planar-centring", name="sim-centring")
        yield CENTRING_ROBOTS


@pytest.fixture(scope="module")
def centring_scenario():
    return load_scenario("planar-centring")


def test_four_features_through_the_pipeline_equal_offline_bit_for_bit(session, centring_robots, centring_scenario,
                                                                      tmp_path):
    lattice = centring_scenario.lattice()
    env = FeatureTableEnv(lattice, rendered_feature_table(centring_scenario))
    starts = [0, 7, 14]
    records = run_remote(session, centring_scenario, centring_robots, starts, 21, 200, "centring-agree",
                         runs_dir=tmp_path)
    final, history = records_theta(records)
    offline = train_vectorized(lattice, env, centring_scenario.learning, 21, starts, iterations=200)
    assert final.shape == (3, 4)
    assert np.array_equal(final, offline.theta)
    assert np.array_equal(np.array([r.final.w for r in records]), offline.w)
    assert np.array_equal(history, offline.theta_history)
    centres = [r.final.feature_memory().centre for r in records]
    assert all(np.array_equal(c[m], env.centre[m]) for c, m in zip(centres, offline.memory.seen))


def test_a_four_feature_run_refuses_a_robot_that_sends_no_centre_distance(session, centring_scenario, tmp_path):
    # clear-1 serves plain planar (the same lattice), whose replies carry no centre_distance
    with pytest.raises(RuntimeError, match="robot clear-1 sends no centre_distance"):
        run_remote(session, centring_scenario, ["clear-1"], [0], 0, 5, "centring-refused", runs_dir=tmp_path)


def test_the_wire_takes_c_and_four_components_and_stays_strict():
    meta = dict(run="r", seq=1, state=3, valid=True, reason=None, stamp=1.0)
    assert b"centre_distance" not in ReplyMeta(**meta).to_json()  # a 3-feature robot's reply, as it always was
    assert ReplyMeta.model_validate_json(ReplyMeta(**meta, centre_distance=0.25).to_json()).centre_distance == 0.25
    with pytest.raises(ValidationError):
        ReplyMeta(**meta, centre_distance=1.5)
    with pytest.raises(ValidationError):
        ReplyMeta.model_validate({**meta, "centre": 0.2})
    status = dict(run_id="r1", learner="l1", status="running", iteration=1, total=2)
    assert len(RunStatus(**status, theta=(1.0, 2.0, 3.0, 4.0)).theta) == 4
    with pytest.raises(ValidationError):
        RunStatus(**status, theta=(1.0, 2.0))
    job = TrainJob(run_id="r1", scenario="planar-centring", iterations=10, theta0=(0.1, 0.2, 0.3, 0.4))
    assert len(job.theta0) == 4
