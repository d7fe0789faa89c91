"""The continuous-action variant (bending increments, snapped to the lattice) and the pixel observation."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tendril.robot_sim.gym_env import ContinuousTendrilEnv, PixelObservation, TendrilEnv, snap_increments

UP, STAY_PROXIMAL, DOWN, LEFT, STAY_DISTAL, RIGHT = range(6)


@pytest.fixture
def scene(planar_scene):
    """The session's planar scene, put back where it was: the environments here share it."""
    before = planar_scene.state
    yield planar_scene
    planar_scene.set_state(before)


@pytest.mark.parametrize("increments, action", [
    ([0.9, 0.1], DOWN),          # the proximal DoF moves +1
    ([-0.6, 0.2], UP),
    ([0.2, -0.7], LEFT),         # the distal DoF has the larger increment
    ([0.1, 0.51], RIGHT),
    ([0.3, -0.2], STAY_PROXIMAL),  # under half a step: the larger DoF stays
    ([-0.1, 0.49], STAY_DISTAL),
    ([0.6, -0.6], DOWN),         # a tie goes to the first DoF
    ([0.0, 0.0], STAY_PROXIMAL),
])
def test_snapping_picks_the_largest_increment_rounded(increments, action):
    assert int(snap_increments(increments)) == action


def test_snapping_works_on_batches():
    batch = np.array([[[0.9, 0.1], [0.2, -0.7]], [[0.0, 0.0], [-1.0, 0.99]]])
    assert snap_increments(batch).tolist() == [[DOWN, LEFT], [STAY_PROXIMAL, UP]]


def test_spaces(scene):
    env = ContinuousTendrilEnv(scene=scene)
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (2,)
    assert env.action_space.low.tolist() == [-1, -1] and env.action_space.high.tolist() == [1, 1]
    assert env.lattice_actions.n == 6
    pixels = PixelObservation(env)
    assert pixels.observation_space.shape == (3, 64, 64) and pixels.observation_space.dtype == np.uint8
    obs, info = pixels.reset(seed=0, options={"state": 3})
    assert pixels.observation_space.contains(obs) and info["state"] == 3
    assert np.array_equal(obs, np.transpose(scene.render(), (2, 0, 1)))


def test_passes_gymnasiums_checker(scene):
    check_env(ContinuousTendrilEnv(scene=scene), skip_render_check=True)


def test_steps_follow_the_lattice_and_eq1(scene):
    env = ContinuousTendrilEnv(scene=scene)
    env.reset(seed=0, options={"state": 3})  # S4, above S9
    obs, r, terminated, truncated, info = env.step(np.array([0.8, -0.1], np.float32))
    assert info["action"] == DOWN and obs["state"] == 8 and r == 5.0 and info["S_obj"] > 0
    obs, r, *_, info = env.step(np.array([0.2, 0.1], np.float32))  # a stay in a goal view
    assert info["action"] == STAY_PROXIMAL and obs["state"] == 8 and r == -0.05
    obs, r, *_, info = env.step(np.array([0.0, 3.0], np.float32))  # clipped to +1: right, to S10
    assert info["action"] == RIGHT and obs["state"] == 9 and r == -5.0
    obs, r, *_, info = env.step(np.array([0.0, 1.0], np.float32))  # S10 is the last distal value
    assert obs["state"] == 9 and r == -100.0 and info["reason"] == "limit"


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.5]), np.zeros((2, 2))])
def test_refuses_non_finite_or_misshapen_actions(scene, bad):
    env = ContinuousTendrilEnv(scene=scene)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite vector of shape"):
        env.step(bad)


def test_seeded_runs_repeat_and_shared_scenes_keep_each_environment_apart(scene):
    def run(env, actions):
        states = [env.reset(seed=5)[0]["state"]]
        rewards = []
        for a in actions:
            obs, r, *_ = env.step(a)
            states.append(obs["state"])
            rewards.append(r)
        return states, rewards

    actions = np.random.default_rng(1).uniform(-1, 1, (30, 2)).astype(np.float32)
    alone = run(ContinuousTendrilEnv(scene=scene), actions)
    assert alone == run(ContinuousTendrilEnv(scene=scene), actions)
    # two environments on one scene, stepped in turn (as SB3's DummyVecEnv does), each as if alone
    a, b = ContinuousTendrilEnv(scene=scene), ContinuousTendrilEnv(scene=scene)
    a.reset(seed=5)
    b.reset(seed=6, options={"state": 14})
    states_a, states_b = [], []
    for x in actions:
        states_a.append(a.step(x)[0]["state"])
        states_b.append(b.step(-x)[0]["state"])
    assert [alone[0][0], *states_a] == alone[0]
    assert states_b != states_a  # b really moved elsewhere meanwhile


def test_the_discrete_environment_is_unchanged_by_a_shared_scene(scene):
    shared = TendrilEnv(scene=scene)
    shared.reset(seed=0, options={"state": 3})
    assert shared.step(DOWN)[0]["state"] == 8
    shared.close()  # a shared scene is the caller's: closing the environment leaves it open
    assert scene.render().shape == (64, 64, 3)


def test_continuous_environments_are_registered():
    for env_id, scenario in (("tendril/PlanarContinuous-v0", "planar"), ("tendril/SpatialContinuous-v0", "spatial")):
        spec = gym.spec(env_id)
        assert spec.entry_point.endswith(":ContinuousTendrilEnv") and spec.kwargs == {"scenario": scenario}
        assert spec.max_episode_steps == 200
