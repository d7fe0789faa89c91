"""The calibrated planar scene: Table I's distance and structure, and the calibration command."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.experiments.table_protocol import paper_table, run_table_protocol, table_one_structure
from tendril.files import load_scenario
from tendril.robot_sim.scene import TendrilScene
from tendril.robot_sim.snapshot import feature_table, state_images


@pytest.fixture(scope="module")
def rendered_planar():
    scenario = load_scenario("planar")
    with TendrilScene(scenario) as scene:
        return scenario, feature_table(scene, state_images(scene))


@pytest.mark.parametrize("seed", [0, 7])
def test_table_one_on_the_rendered_scene_is_within_1_5_points_with_its_structure(rendered_planar, seed):
    """What `tendril experiment planar` gives through the pipeline (bit for bit, test_pipeline_equals_offline)."""
    scenario, table = rendered_planar
    lattice = scenario.lattice()
    result = run_table_protocol(lattice, FeatureTableEnv(lattice, table), scenario.learning, seed)
    paper = np.asarray(paper_table()["percent"])
    assert np.abs(result.percent - paper).mean() < 1.5
    structure = table_one_structure(lattice, result.percent)
    assert structure["stay_states"] == ["S5", "S9", "S12"]
    assert structure["max_off_lattice_percent"] < 0.5 and structure["min_into_goal_percent"] > 70


def test_seeds_0_and_7_agree_within_0_8_points(rendered_planar):
    scenario, table = rendered_planar
    lattice = scenario.lattice()
    env = FeatureTableEnv(lattice, table)
    a, b = (run_table_protocol(lattice, env, scenario.learning, seed).percent for seed in (0, 7))
    paper = np.asarray(paper_table()["percent"])
    assert abs(np.abs(a - paper).mean() - np.abs(b - paper).mean()) < 0.8


def test_calibrate_prints_each_state_and_the_offline_distance(tmp_path):
    done = subprocess.run([sys.executable, "-m", "tendril", "experiment", "calibrate", "--scenario", "planar",
                           "--out", str(tmp_path), "--seed", "3"], capture_output=True, text=True, timeout=300,
                          env={**__import__("os").environ, "COLUMNS": "120"})
    assert done.returncode == 0, done.stderr
    assert "the goal is seen from 3 states: S5, S9, S12" in done.stdout
    assert "offline Table I, scene reading" in done.stdout and "(seeds [3])" in done.stdout
    report = json.loads((tmp_path / "calibration.json").read_text())
    looks = {row["state"]: row["looks"] for row in report["states"]}
    assert [s for s, v in looks.items() if v == "up"] == ["S4", "S8", "S12"]
    assert [s for s, v in looks.items() if v == "down"] == ["S2", "S6", "S10", "S14"]
    assert report["offline_table_one"]["seeds"] == [3] and FeatureTable.model_validate_json(
        (tmp_path / "features.json").read_text()).states[0] == "S1"
