"""Judging a search policy the same way whatever learned it: QAC's table or a network's.

Every method ends with a table pi(a|s) over the lattice, since the deep-RL
policies see only the tip image and each state has one image. The share of
evaluation episodes that reach a goal view is then computed exactly from the
table and the scene's transitions (an absorbing Markov chain), not sampled: one
episode from every allowed start that is not a goal view, ``horizon`` steps at
most, success if the robot enters a goal view.

Two goal views, from the rendered S_obj of every state:

- ``best_view``: the states where S_obj is at its maximum (planar: S12, where
  the goal fills the view), the paper's "best state" (Sec. IV.A);
- ``goal_in_view``: every state that sees the goal (S_obj > 0), what Eq. 1
  rewards and what the paper calls an acceptable state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.core.lattice import OFF_LATTICE, Lattice
from tendril.core.scenario import Scenario
from tendril.core.tables import scene_tables
from tendril.core.vectorized import train_vectorized

SUCCESS_THRESHOLD = 0.95
HORIZON = 20  # steps per evaluation episode: over three times the planar lattice's longest path to S12


@dataclass
class SceneTruth:
    """What the renderer shows in every state, for judging policies (no learner is told any of it)."""

    lattice: Lattice
    images: np.ndarray  # (n_states, H, W, 3) uint8
    table: FeatureTable
    env: FeatureTableEnv  # the scene's transitions, replayed offline
    allowed: np.ndarray  # (n_states,) bool: not forbidden by a virtual obstacle

    @property
    def next_state(self) -> np.ndarray:
        """(n_states, n_actions): where each action leads; a refused move stays."""
        here = np.arange(self.lattice.n_states)[:, None]
        return np.where(self.env.targets == OFF_LATTICE, here, self.env.targets)

    def goal_views(self) -> dict[str, np.ndarray]:
        s_obj = np.asarray(self.table.S_obj)
        best = s_obj.max()
        return {"best_view": (s_obj == best) & (best > 0), "goal_in_view": s_obj > 0}


def render_truth(scene) -> SceneTruth:
    """Every state's picture from ``scene`` (a TendrilScene), the pictures its environments show: the scene
    is deterministic. Leaves the scene at its last state."""
    from tendril.robot_sim.snapshot import feature_table, state_images

    scenario, lattice = scene.scenario, scene.lattice
    images = np.stack(state_images(scene))
    table = feature_table(scene, list(images))
    allowed = np.array([not scene.forbidden(s) for s in range(lattice.n_states)])
    env = FeatureTableEnv(lattice, table, scenario.virtual_state_indices())
    return SceneTruth(lattice, images, table, env, allowed)


def reach_probability(table: np.ndarray, next_state: np.ndarray, goal: np.ndarray, horizon: int) -> np.ndarray:
    """P(enter a goal state within ``horizon`` steps | start s), for every s, under the policy ``table``.

    ``table`` is (n_states, n_actions) or a batch (..., n_states, n_actions);
    goal states are absorbing, so the probability is that of being in one
    after ``horizon`` steps.
    """
    n = next_state.shape[0]
    onehot = np.eye(n)[next_state]  # (n, A, n): action a in state s leads to s'
    move = np.einsum("...sa,san->...sn", table, onehot)
    move = np.where(goal[:, None], np.eye(n), move)
    reached = goal.astype(np.float64)
    for _ in range(horizon):
        reached = np.einsum("...sn,...n->...s", move, reached)
    return reached


def success_rate(table: np.ndarray, truth: SceneTruth, goal: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """Share of evaluation episodes (one from every allowed non-goal start) that reach the goal view."""
    starts = truth.allowed & ~goal
    return reach_probability(table, truth.next_state, goal, horizon)[..., starts].mean(axis=-1)


def rates(table: np.ndarray, truth: SceneTruth, horizon: int) -> dict[str, float]:
    return {name: float(success_rate(table, truth, goal, horizon)) for name, goal in truth.goal_views().items()}


def steps_to(curve: list[dict], key: str, threshold: float = SUCCESS_THRESHOLD) -> int | None:
    """The first evaluated step count at which the success rate reached ``threshold``; None if never."""
    return next((point["steps"] for point in curve if point[key] >= threshold), None)


def qac_curve(scenario: Scenario, truth: SceneTruth, seed: int, iterations: int, every: int,
              horizon: int) -> tuple[list[dict], np.ndarray, np.ndarray]:
    """Algorithm 1 on the rendered scene, one execution from every allowed state (vectorized trainer).

    Returns the learning curve (steps = iterations of an execution, each point
    the mean over executions of their policy's success rates), the mean final
    table (n_states, n_actions) and the executions' final theta. Policies are
    read on the run's merged observations: the scene reading of Table I.
    """
    starts = np.flatnonzero(truth.allowed)
    result = train_vectorized(truth.lattice, truth.env, scenario.learning, seed, starts, iterations=iterations)
    curve = []
    for t in sorted({*range(0, iterations + 1, every), iterations}):
        tables = scene_tables(truth.lattice, result.memory, result.theta_history[t])
        curve.append({"steps": t, **{name: float(np.mean(success_rate(tables, truth, goal, horizon)))
                                     for name, goal in truth.goal_views().items()}})
    final = scene_tables(truth.lattice, result.memory, result.theta).mean(axis=0)
    return curve, final, result.theta
