"""Sec. III.C's claim, measured: obstacles, virtual or physical, restrict the learned policy.

For a scenario with obstacles, every execution's final policy is checked
against the scene's truth (a snapshot of the renderer, which the learner
never sees): the probability it gives each blocked move, and whether,
followed from every start state, it reaches a state that sees the goal.
"""

from __future__ import annotations

import numpy as np

from ..core.feature_table import FeatureTableEnv
from ..core.features import FeatureMemory
from ..core.qac import policy_table
from ..policy_file import merged_memory
from ..core.lattice import OFF_LATTICE
from ..core.policy import sample_action

OBSTACLE_SCENARIOS = ("planar-virtual", "planar-obstacle", "spatial-virtual", "spatial-obstacle")


def run_policy(lattice, result) -> np.ndarray:
    """The policy a run stores (policy_file.py): mean theta over what all its executions observed."""
    memories = [FeatureMemory(*(getattr(result.memory, k)[i] for k in ("seen", "i_avg", "s_obj", "blocked")))
                for i in range(len(result.theta))]
    return policy_table(lattice, merged_memory(memories), result.theta.mean(axis=0))


def truly_blocked(env: FeatureTableEnv) -> np.ndarray:
    """(n_states, n_actions) mask of the moves the scene refuses though the lattice allows them."""
    return (env.targets == OFF_LATTICE) & (env.lattice.neighbours != OFF_LATTICE)


def reach_rate(env: FeatureTableEnv, policies: np.ndarray, seed: int, episodes_per_start: int = 5,
               max_steps: int = 100) -> float:
    """Share of episodes, from every allowed start state, that reach a goal-viewing state.

    ``policies`` is (N, n_states, n_actions); each execution's policy is followed
    ``episodes_per_start`` times from each start, with the scene's real transitions.
    """
    n_exec, n_states, _ = policies.shape
    rng = np.random.default_rng(seed)
    starts = np.arange(n_states)
    state = np.tile(np.repeat(starts, episodes_per_start), n_exec)
    which = np.repeat(np.arange(n_exec), n_states * episodes_per_start)
    goal = env.s_obj > 0
    reached = goal[state].copy()
    for _ in range(max_steps):
        action = sample_action(policies[which, state], rng.random(len(state)))
        state, _valid = env.step(state, action)
        reached |= goal[state]
    return float(reached.mean())


def obstacle_report(env: FeatureTableEnv, policies: np.ndarray, seed: int = 0) -> dict:
    blocked = truly_blocked(env)
    probs = policies[:, blocked]  # (N, number of blocked moves)
    return {
        "blocked_moves": int(blocked.sum()),
        "blocked_probability_max": float(probs.max()) if probs.size else 0.0,
        "blocked_probability_mean": float(probs.mean()) if probs.size else 0.0,
        "reach_goal_rate": reach_rate(env, policies, seed),
    }
