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

For deep RL on raw pixels (the paper's Sec. IV future work): ``PixelObservation``
gives the tip image alone, channel-first, and ``ContinuousTendrilEnv``
(``tendril/PlanarContinuous-v0``, ``tendril/SpatialContinuous-v0``) takes
bending increments as a Box, one component per DoF in lattice steps, snapped to
the lattice's action (``snap_increments``). Snapping keeps the MDP the one the
actor-critic learner and the discrete environment face (same states, Eq. 1,
obstacle checks, Table I's layout); rendering is not the reason, a 64 x 64
frame costs about 3 ms.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tendril.core.features import image_features
from tendril.core.lattice import STEPS
from tendril.core.rewards import reward, sees_goal
from tendril.files import load_scenario


class TendrilEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str = "planar", render_mode: str | None = None, scene=None):
        """``scene``: a TendrilScene to share with other environments (each keeps its own state and poses
        the scene at it before a move); the caller closes it. A new scene's first picture costs seconds."""
        from .scene import TendrilScene

        self._owns_scene = scene is None
        self.scenario = load_scenario(scenario) if scene is None else scene.scenario
        self.scene = TendrilScene(self.scenario) if scene is None else scene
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
        return self._lattice_step(int(action))

    def _lattice_step(self, action: int):
        if not self._owns_scene:  # another environment may have moved the shared scene
            self.scene.set_state(self._state)
        before, s_obj_before = self.scene.state, self._s_obj
        valid, reason = self.scene.step(int(action))
        obs, info = self._observe(valid, reason)
        r = float(reward(valid, self.scene.state != before, s_obj_before, self._s_obj))
        return obs, r, False, False, info

    def render(self):
        return None if self._image is None else self._image.copy()

    def close(self):
        if self.scene is not None and self._owns_scene:  # gymnasium allows close() twice
            self.scene.close()
        self.scene = None

    def _observe(self, valid: bool, reason: str | None):
        self._image = self.scene.render()
        self._state = int(self.scene.state)
        i_avg, self._s_obj = image_features(self._image, self.scenario.segmentation)
        obs = {"image": self._image.copy(), "state": int(self.scene.state)}
        return obs, {"valid": valid, "reason": reason, "I_avg": i_avg, "S_obj": self._s_obj,
                     "state": int(self.scene.state)}


def snap_increments(increments) -> np.ndarray:
    """The lattice action for bending increments (..., n_dof), each in lattice steps.

    The lattice moves one DoF per action, so the DoF with the largest |increment|
    moves, by its increment rounded to -1, 0 or +1: under half a step it stays
    (that DoF's stay action, as Table I has one stay per DoF). Ties go to the
    first DoF.
    """
    x = np.asarray(increments, dtype=np.float64)
    dof = np.argmax(np.abs(x), axis=-1)
    step = np.clip(np.rint(np.take_along_axis(x, dof[..., None], axis=-1)[..., 0]), -1, 1).astype(np.int64)
    return dof * len(STEPS) + (step - STEPS[0])


class ContinuousTendrilEnv(TendrilEnv):
    """The same task with bending increments as actions: a Box in [-1, 1] per DoF, snapped to the lattice.

    ``info["action"]`` is the lattice action taken. Out-of-range increments are
    clipped (as SB3 clips a Box policy's samples); a wrong shape or a non-finite
    value is refused.
    """

    def __init__(self, scenario: str = "planar", render_mode: str | None = None, scene=None):
        super().__init__(scenario, render_mode, scene)
        self.lattice_actions = self.action_space
        self.action_space = spaces.Box(-1.0, 1.0, (len(self.scene.lattice.dofs),), np.float32)

    def step(self, action):
        x = np.asarray(action, dtype=np.float64)
        if x.shape != self.action_space.shape or not np.isfinite(x).all():
            raise ValueError(f"action {action!r} is not a finite vector of shape {self.action_space.shape}")
        lattice_action = int(snap_increments(np.clip(x, -1.0, 1.0)))
        obs, r, terminated, truncated, info = self._lattice_step(lattice_action)
        return obs, r, terminated, truncated, {**info, "action": lattice_action}


class PixelObservation(gym.ObservationWrapper):
    """The tip image alone, channel-first (C, H, W) uint8 as SB3's CnnPolicy takes it; the state stays in info."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        height, width, channels = env.observation_space["image"].shape
        self.observation_space = spaces.Box(0, 255, (channels, height, width), np.uint8)

    def observation(self, observation):
        return np.ascontiguousarray(np.transpose(observation["image"], (2, 0, 1)))


class GoalInView(gym.Wrapper):
    """The search as episodes: ``terminated`` once the tip camera sees the goal (S_obj > 0)."""

    def step(self, action):
        obs, r, terminated, truncated, info = self.env.step(action)
        return obs, r, terminated or bool(sees_goal(info["S_obj"])), truncated, info


def register_envs() -> None:
    for name, scenario in (("Planar", "planar"), ("Spatial", "spatial")):
        for suffix, entry in (("", "TendrilEnv"), ("Continuous", "ContinuousTendrilEnv")):
            env_id = f"tendril/{name}{suffix}-v0"
            if env_id not in gym.registry:
                gym.register(id=env_id, entry_point=f"tendril.robot_sim.gym_env:{entry}",
                             kwargs={"scenario": scenario}, max_episode_steps=200)


register_envs()
