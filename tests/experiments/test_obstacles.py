"""Obstacles restrict the learned policy (offline on features rendered by the real scene)."""

import numpy as np
import pytest

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.vectorized import train_vectorized
from tendril.experiments.obstacles import obstacle_report, run_policy, split_memory
from tendril.files import load_scenario
from tendril.robot_sim.scene import TendrilScene
from tendril.robot_sim.snapshot import feature_table, state_images

SCENARIOS = ("planar-virtual", "planar-obstacle")


@pytest.mark.parametrize("path", SCENARIOS)
def test_policy_avoids_blocked_moves_and_still_finds_the_goal(path):
    scenario = load_scenario(path)
    with TendrilScene(scenario) as scene:
        table = feature_table(scene, state_images(scene))
    lattice = scenario.lattice()
    env = FeatureTableEnv(lattice, table, scenario.virtual_state_indices())
    starts = [s for s in range(lattice.n_states) if s not in scenario.virtual_state_indices()]
    result = train_vectorized(lattice, env, scenario.learning, 0, np.repeat(starts, 2))
    policy, merged = run_policy(lattice, split_memory(result.memory), result.theta)
    report = obstacle_report(env, policy[None], starts, merged.seen, met=merged.blocked)
    assert report["blocked_moves"] > 0 and report["blocked_moves_met"] == report["blocked_moves"]
    assert report["blocked_probability_max_met"] < 0.01
    assert report["blocked_moves_in_observed_states"] == report["blocked_moves"]
    assert report["blocked_probability_max_all"] < 0.01
    assert report["blocked_tries_per_step"] < 0.01
    assert report["reach_goal_rate"] > 0.95
