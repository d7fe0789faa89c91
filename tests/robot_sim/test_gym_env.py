import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tendril.robot_sim.gym_env  # noqa: F401 - registers the environments


@pytest.fixture(scope="module")
def planar_env():
    env = gym.make("tendril/Planar-v0")
    yield env
    env.close()


def test_passes_gymnasiums_checker():
    env = gym.make("tendril/Planar-v0").unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_rewards_follow_eq1(planar_env):
    obs, info = planar_env.reset(seed=0, options={"state": 3})  # S4, next to S9
    assert obs["state"] == 3 and obs["image"].shape == (64, 64, 3)
    obs, r, terminated, truncated, info = planar_env.step(2)  # down into S9: sees the goal
    assert obs["state"] == 8 and r == 5.0 and info["S_obj"] > 0 and not terminated
    obs, r, *_ , info = planar_env.step(2)  # down again, to S14: leaves the goal
    assert obs["state"] == 13 and r == -5.0
    obs, r, *_ , info = planar_env.step(2)  # off the lattice
    assert obs["state"] == 13 and r == -100.0 and info["reason"] == "limit"


def test_seeded_resets_repeat(planar_env):
    a = planar_env.reset(seed=42)[0]["state"]
    b = planar_env.reset(seed=42)[0]["state"]
    assert a == b


def test_spatial_env_registered():
    spec = gym.spec("tendril/Spatial-v0")
    assert spec.kwargs["scenario"] == "spatial"
    env = gym.make("tendril/Spatial-v0")
    try:
        obs, _ = env.reset(seed=1)
        assert env.action_space.n == 12 and 0 <= obs["state"] < 135
        assert np.isfinite(env.step(env.action_space.sample())[1])
    finally:
        env.close()


def test_the_task_continues_and_goal_in_view_makes_it_episodic(planar_env):
    from tendril.robot_sim.gym_env import GoalInView

    assert planar_env.spec.max_episode_steps == 200  # truncated there; never terminated by the env itself
    planar_env.reset(seed=0, options={"state": 3})
    *_, terminated, truncated, info = planar_env.step(2)  # into S9: the goal is in view
    assert info["S_obj"] > 0 and not terminated and not truncated
    episodic = GoalInView(planar_env)
    episodic.reset(seed=0, options={"state": 3})
    *_, terminated, _, info = episodic.step(3)  # S4 -> left, away from the goal
    assert info["S_obj"] == 0 and not terminated
    episodic.reset(seed=0, options={"state": 3})
    *_, terminated, _, info = episodic.step(2)
    assert info["S_obj"] > 0 and terminated
