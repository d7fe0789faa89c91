"""Scenes built once per test session: a SAPIEN renderer's first picture costs seconds.

While one scene is alive, later scenes start fast (the render pipeline stays
set up), so ``planar_scene`` is session-scoped and ``make_scene`` builds
short-lived variants of a scenario beside it.
"""

import numpy as np
import pytest

from tendril.core.features import image_features
from tendril.files import load_scenario
from tendril.robot_sim.scene import TendrilScene


@pytest.fixture(scope="session")
def planar_scene():
    with TendrilScene(load_scenario("planar")) as scene:
        scene.render()  # pays the pipeline set-up once, for every scene of the session
        yield scene


@pytest.fixture(scope="session")
def planar_features(planar_scene):
    """(I_avg, S_obj) per planar state, from the real renderer."""
    features = []
    for state in range(planar_scene.lattice.n_states):
        planar_scene.set_state(state)
        features.append(image_features(planar_scene.render(), planar_scene.scenario.segmentation))
    planar_scene.set_state(7)
    return np.array(features)


@pytest.fixture
def make_scene(planar_scene):
    """``make_scene(name, **updates)``: a fresh scene of a scenario with top-level fields replaced."""
    built = []

    def make(name="planar", cache_images=True, **updates):
        scenario = load_scenario(name)
        data = scenario.model_dump()
        data.update(updates)
        scene = TendrilScene(type(scenario).model_validate(data), cache_images=cache_images)
        built.append(scene)
        return scene

    yield make
    for scene in built:
        scene.close()
