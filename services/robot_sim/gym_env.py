"""Gymnasium environments over the simulator, so other learners can try the task.

``tendril/Planar-v0`` and ``tendril/Spatial-v0``: observations are the tip
image and the lattice state, actions the lattice's, rewards Eq. 1 computed
from the image features exactly as the actor-critic learner sees them.
The scene runs in this process; no Zenoh is involved.

Episodes: the paper's task is a continuing one (Algorithm 1 learns over a fixed
number of iterations, and staying where the goal is in view keeps paying), so
the environment never terminates; ``gym.make`` truncates an episode after 200
steps (``max_episode_steps``). For the search as episodes, wrap it in
``GoalInView``, which terminates once the camera sees the goal (S_obj > 0).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tendril.core.features import image_features
from tendril.core.rewards import reward, sees_goal
from tendril.files import load_scenario


class TendrilEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str = "planar", render_mode: str | None = None):
        from .scene import TendrilScene

        self.scenario = load_scenario(scenario)
        self.scene = TendrilScene(self.scenario)
        lattice = self.scene.lattice
        cam = self.scenario.camera
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            "state": spaces.Discrete(lattice.n_states),
        })
        self.action_space = spaces.Discrete(lattice.n_actions)
        self.render_mode = render_mode
        self._virtual = set(self.scenario.virtual_state_indices())
        self._image: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        allowed = [s for s in range(self.scene.lattice.n_states) if s not in self._virtual]
        start = (options or {}).get("state")
        if start is None:
            start = int(self.np_random.choice(allowed))
        elif start not in allowed:
            raise ValueError(f"start state {start} is outside the lattice or forbidden")
        self.scene.set_state(int(start))
        obs, info = self._observe(True, None)
        return obs, info

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        before, s_obj_before = self.scene.state, self._s_obj
        valid, reason = self.scene.step(int(action))
        obs, info = self._observe(valid, reason)
        r = float(reward(valid, self.scene.state != before, s_obj_before, self._s_obj))
        return obs, r, False, False, info

    def render(self):
        return None if self._image is None else self._image.copy()

    def close(self):
        if self.scene is not None:  # gymnasium allows close() twice
            self.scene.close()
            self.scene = None

    def _observe(self, valid: bool, reason: str | None):
        self._image = self.scene.render()
        i_avg, self._s_obj = image_features(self._image, self.scenario.segmentation)
        obs = {"image": self._image.copy(), "state": int(self.scene.state)}
        return obs, {"valid": valid, "reason": reason, "I_avg": i_avg, "S_obj": self._s_obj}


class GoalInView(gym.Wrapper):
    """The search as episodes: ``terminated`` once the tip camera sees the goal (S_obj > 0)."""

    def step(self, action):
        obs, r, terminated, truncated, info = self.env.step(action)
        return obs, r, terminated or bool(sees_goal(info["S_obj"])), truncated, info


def register_envs() -> None:
    for env_id, scenario in (("tendril/Planar-v0", "planar"), ("tendril/Spatial-v0", "spatial")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="tendril.robot_sim.gym_env:TendrilEnv",
                         kwargs={"scenario": scenario}, max_episode_steps=200)


register_envs()
