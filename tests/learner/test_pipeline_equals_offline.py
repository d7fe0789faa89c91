"""Through the pipeline or offline on the rendered features, a seeded run learns the same bits.

This is what lets the offline protocol (0.2 s) stand for the pipeline's (minutes): the learner
sees nothing but the images, and the images are the scene's.
"""

import numpy as np

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.vectorized import train_vectorized
from tendril.experiments.pipeline import records_theta, run_remote
from tendril.experiments.table_protocol import run_table_protocol, table_one_structure
from tendril.robot_sim.scene import TendrilScene
from tendril.robot_sim.snapshot import feature_table, state_images


def rendered_env(scenario):
    with TendrilScene(scenario) as scene:
        return FeatureTableEnv(scenario.lattice(), feature_table(scene, state_images(scene)))


def test_pipeline_and_offline_agree_bit_for_bit(session, planar_scenario, tmp_path):
    lattice = planar_scenario.lattice()
    env = rendered_env(planar_scenario)
    starts = [0, 7, 14]
    records = run_remote(session, planar_scenario, ["clear-1", "clear-2"], starts, 21, 400, "agree",
                         runs_dir=tmp_path)
    final, history = records_theta(records)
    offline = train_vectorized(lattice, env, planar_scenario.learning, 21, starts, iterations=400)
    assert np.array_equal(final, offline.theta)
    assert np.array_equal(np.array([r.final.w for r in records]), offline.w)
    assert np.array_equal(history, offline.theta_history)


def test_table_one_structure_on_the_rendered_scene(planar_scenario):
    """With the pipeline equal to offline, this is Table I's protocol through the pipeline."""
    lattice = planar_scenario.lattice()
    result = run_table_protocol(lattice, rendered_env(planar_scenario), planar_scenario.learning, seed=0)
    report = table_one_structure(lattice, result.percent)
    assert report["stay_states"] == ["S5", "S9", "S12"]
    assert report["max_off_lattice_percent"] < 0.5
    assert report["min_into_goal_percent"] > 70.0
