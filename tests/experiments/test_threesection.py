"""The shipped three-section scenarios: their lattices, what their cameras see, learned through the pipeline."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from tendril.core.features import image_features
from tendril.core.lattice import MAX_STATES
from tendril.files import load_scenario
from tendril.robot_sim.scene import TendrilScene


def tendril(*args, timeout=300):
    done = subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.mark.parametrize("name, sections, shape, actions", [
    ("planar-3", 3, (3, 3, 5), 9),
    ("spatial-3", 3, (3, 3, 3, 3, 3, 3), 18),
])
def test_the_three_section_lattices(name, sections, shape, actions):
    scenario = load_scenario(name)
    lattice = scenario.lattice()
    assert len(scenario.robot.sections) == sections and lattice.shape == shape
    assert lattice.n_actions == actions and lattice.n_states == int(np.prod(shape)) < MAX_STATES
    assert np.isclose(scenario.robot_length_m, 1.5)


def sees(scene, state):
    scene.set_state(state)
    return image_features(scene.render(), scene.scenario.segmentation)[1]


def test_planar_3_sees_its_goal_where_docs_say():
    with TendrilScene(load_scenario("planar-3")) as scene:
        s_obj = {scene.lattice.state_name(s): sees(scene, s) for s in range(scene.lattice.n_states)}
    assert sorted(n for n, v in s_obj.items() if v > 0.9) == ["S34", "S37"]
    assert sorted((n for n, v in s_obj.items() if v > 0), key=lambda n: int(n[1:])) == [
        "S6", "S10", "S14", "S16", "S20", "S24", "S28", "S34", "S37", "S41"]


def test_spatial_3_renders_goal_views_and_others():
    with TendrilScene(load_scenario("spatial-3")) as scene:
        named = scene.lattice.state_index
        assert sees(scene, named("S34")) == 1.0 and sees(scene, named("S55")) == 1.0
        assert sees(scene, named("S1")) == 0.0 and sees(scene, named("S729")) == 0.0


@pytest.mark.parametrize("name", ["planar-3", "spatial-3"])
def test_the_spatial_experiment_learns_a_three_section_scenario_through_the_pipeline(tmp_path, name):
    out = tendril("experiment", "spatial", "--scenario", name, "--out", str(tmp_path), "--runs", "2",
                  "--iterations", "30")
    assert "2 runs on 2 robots over Zenoh" in out
    data = json.loads((tmp_path / "seeds.json").read_text())
    assert data["scenario"] == name and data["last"] == 30
    theta = json.loads((tmp_path / "theta.json").read_text())
    assert len(theta["mean"]) == 31 and len(theta["final"]) == 2
    assert cv2.imread(str(tmp_path / "fig4_spatial_theta.png")) is not None
