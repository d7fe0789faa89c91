"""PPO and SAC from Stable-Baselines3 on the tip camera's pixels (the paper's Sec. IV future work).

Imported only by ``tendril experiment baseline`` once it has checked that torch
and stable-baselines3 are installed (the ``baseline`` extra).

The task is the paper's: Eq. 1's reward, the discount gamma of the scenario,
random start states, episodes cut after ``episode_steps`` (a truncation, which
SB3 bootstraps: the task itself continues). The policy sees only the 64 x 64
image, channel-first. SB3's NatureCNN fits it (8x8/4, 4x4/2, 3x3/1 leave 4 x 4
of 64 channels) but costs about 3.7 M multiply-adds a picture, which makes SAC's
per-step updates take a third of a second on one core; ``SmallCNN`` keeps its
first two layers at half the width and drops the third (1.1 M), for both
methods alike. PPO acts on the lattice's actions; SAC on bending increments
(``ContinuousTendrilEnv``), snapped to the lattice.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from tendril.robot_sim.gym_env import ContinuousTendrilEnv, PixelObservation, TendrilEnv, snap_increments

from .baseline_eval import SceneTruth, rates

ALGOS = ("ppo", "sac")
EPISODE_STEPS = 50
PPO_ENVS = 4
SAC_SAMPLES = 4000  # increments drawn per state to read SAC's policy as lattice-action probabilities


class SmallCNN(BaseFeaturesExtractor):
    """NatureCNN's first two layers at half width, then one linear layer: 64 x 64 -> 15 x 15 -> 6 x 6 -> 128."""

    def __init__(self, observation_space, features_dim: int = 128):
        super().__init__(observation_space, features_dim)
        channels = observation_space.shape[0]
        self.cnn = nn.Sequential(nn.Conv2d(channels, 16, 8, stride=4), nn.ReLU(),
                                 nn.Conv2d(16, 32, 4, stride=2), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, *observation_space.shape)).shape[1]
        self.linear = nn.Sequential(nn.Linear(flat, features_dim), nn.ReLU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.linear(self.cnn(observations))


NETWORK = {"features_extractor_class": SmallCNN}


@dataclass
class Trained:
    curve: list[dict] = field(default_factory=list)  # {"steps", "best_view", "goal_in_view"}
    table: np.ndarray | None = None  # (n_states, n_actions), the final policy
    wall_time_s: float = 0.0


def policy_table(model, algo: str, truth: SceneTruth, seed: int) -> np.ndarray:
    """pi(a|s) of the network for every state, from that state's picture."""
    obs = torch.as_tensor(np.ascontiguousarray(truth.images.transpose(0, 3, 1, 2)), device=model.device)
    with torch.no_grad():
        if algo == "ppo":
            return model.policy.get_distribution(obs).distribution.probs.cpu().numpy().astype(np.float64)
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
    # SAC's policy is a tanh-squashed Gaussian over increments: its probability of each lattice action is
    # the share of samples that snap to it (seeded, so a table is reproducible)
    mean, std = mean.cpu().numpy(), np.exp(log_std.cpu().numpy())
    noise = np.random.Generator(np.random.PCG64(seed)).standard_normal((SAC_SAMPLES, *mean.shape))
    actions = snap_increments(np.tanh(mean + std * noise))  # (samples, n_states)
    n_actions = truth.lattice.n_actions
    counts = [np.bincount(actions[:, s], minlength=n_actions) for s in range(truth.lattice.n_states)]
    return np.stack(counts) / SAC_SAMPLES


class _Evaluate(BaseCallback):
    """Every ``every`` environment steps, the policy's success rates on the scene (exact, baseline_eval)."""

    def __init__(self, algo: str, truth: SceneTruth, every: int, horizon: int, seed: int, out: Trained, progress):
        super().__init__()
        self.algo, self.truth, self.every, self.horizon, self.seed = algo, truth, every, horizon, seed
        self.out, self.progress, self.next_at = out, progress, 0

    def record(self) -> None:
        table = policy_table(self.model, self.algo, self.truth, self.seed)
        self.out.curve.append({"steps": int(self.num_timesteps), **rates(table, self.truth, self.horizon)})
        self.out.table = table
        self.next_at = self.num_timesteps + self.every

    def _on_training_start(self) -> None:
        self.record()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self.record()
        if self.progress is not None:
            self.progress(self.num_timesteps)
        return True


def make_model(algo: str, scene, steps: int, seed: int):
    """The SB3 model and its vectorized environment; hyper-parameters are SB3's defaults except as noted.

    Every environment shares ``scene`` (a TendrilScene): a new scene's first
    picture costs seconds, a minute under load.
    """
    gamma = scene.scenario.learning.gamma  # the paper's 0.95: at SB3's 0.99 leaving S9 and coming back would pay

    def pixels(env_class):
        return lambda: PixelObservation(gym.wrappers.TimeLimit(env_class(scene=scene), EPISODE_STEPS))

    if algo == "ppo":
        venv = make_vec_env(pixels(TendrilEnv), n_envs=PPO_ENVS, seed=seed)
        # short rollouts and 4 epochs: more policy updates per step on a task of a few steps per episode
        return PPO("CnnPolicy", venv, n_steps=128, batch_size=128, n_epochs=4, gamma=gamma, ent_coef=0.01,
                   policy_kwargs=NETWORK, seed=seed, device="cpu", verbose=0)
    venv = make_vec_env(pixels(ContinuousTendrilEnv), n_envs=1, seed=seed)
    # SB3's default replay buffer (10^6 image pairs) would take 24 GB; the run never needs more than its steps
    return SAC("CnnPolicy", venv, buffer_size=max(1000, min(steps, 20_000)), learning_starts=min(1000, steps // 4),
               batch_size=64, gamma=gamma, seed=seed, device="cpu", verbose=0,
               # one CNN for actor and critics (trained by the critics' loss): half the convolutions per update
               policy_kwargs={**NETWORK, "share_features_extractor": True})


def train_baseline(algo: str, scene, truth: SceneTruth, steps: int, seed: int, every: int, horizon: int,
                   progress=None) -> Trained:
    """Train ``algo`` for ``steps`` environment interactions, evaluating it as it learns."""
    torch.set_num_threads(1)  # one thread: the same seed gives the same network, and the machine is shared
    out = Trained()
    started = time.perf_counter()
    model = make_model(algo, scene, steps, seed)
    callback = _Evaluate(algo, truth, every, horizon, seed, out, progress)
    model.learn(total_timesteps=steps, callback=callback)
    # PPO trains on its last rollout after the last step: the final policy is read after learn()
    callback.num_timesteps = model.num_timesteps
    if out.curve[-1]["steps"] == model.num_timesteps:
        out.curve.pop()
    callback.record()
    out.wall_time_s = time.perf_counter() - started
    model.get_env().close()
    return out
