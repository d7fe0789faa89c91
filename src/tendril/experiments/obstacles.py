"""Sec. III.C's claim, measured: obstacles, virtual or physical, restrict the learned policy.

For a scenario with obstacles, the policy a run stores is checked against
the scene's truth (a snapshot of the renderer, which the learner never sees):
the probability it gives each blocked move, how often following it tries
one, and whether, followed from every state the robot can be in, it reaches
a state that sees the goal.
"""

from __future__ import annotations

import numpy as np

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.features import FeatureMemory
from tendril.core.lattice import OFF_LATTICE
from tendril.core.policy import sample_action
from tendril.core.qac import policy_table
from tendril.core.tables import merged_memory

OBSTACLE_SCENARIOS = ("planar-virtual", "planar-obstacle", "spatial-virtual", "spatial-obstacle")


def run_policy(lattice, memories: list[FeatureMemory], thetas: np.ndarray) -> tuple[np.ndarray, FeatureMemory]:
    """The policy a run stores (policy_file.py): mean theta over what all its executions observed."""
    merged = merged_memory(memories)
    return policy_table(lattice, merged, np.mean(thetas, axis=0)), merged


def split_memory(memory: FeatureMemory) -> list[FeatureMemory]:
    """A batched memory as one memory per execution."""
    return [FeatureMemory(memory.seen[i], memory.i_avg[i], memory.s_obj[i], memory.blocked[i])
            for i in range(len(memory.seen))]


def truly_blocked(env: FeatureTableEnv) -> np.ndarray:
    """(n_states, n_actions) mask of the moves the scene refuses though the lattice allows them."""
    return (env.targets == OFF_LATTICE) & (env.lattice.neighbours != OFF_LATTICE)


def reachable_states(env: FeatureTableEnv, starts) -> np.ndarray:
    """The states the robot can be in: those its real moves reach from the start states."""
    reach = np.zeros(env.lattice.n_states, bool)
    frontier = list(set(int(s) for s in starts))
    reach[frontier] = True
    while frontier:
        targets = env.targets[frontier].ravel()
        new = np.unique(targets[(targets >= 0) & ~reach[np.maximum(targets, 0)]])
        reach[new] = True
        frontier = new.tolist()
    return reach


def rollouts(env: FeatureTableEnv, policies: np.ndarray, starts: np.ndarray, seed: int, episodes_per_start: int = 5,
             max_steps: int = 100) -> tuple[float, float]:
    """(share of episodes that reach a goal-viewing state, share of steps that try a blocked move).

    ``policies`` is (N, n_states, n_actions); each is followed ``episodes_per_start``
    times from each start, with the scene's real transitions.
    """
    n_exec, n_states = policies.shape[0], len(starts)
    rng = np.random.default_rng(seed)
    blocked = truly_blocked(env)
    tries = steps = 0
    state = np.tile(np.repeat(starts, episodes_per_start), n_exec)
    which = np.repeat(np.arange(n_exec), n_states * episodes_per_start)
    goal = env.s_obj > 0
    reached = goal[state].copy()
    for _ in range(max_steps):
        action = sample_action(policies[which, state], rng.random(len(state)))
        searching = ~reached
        tries += int((blocked[state, action] & searching).sum())
        steps += int(searching.sum())
        state, _valid = env.step(state, action)
        reached |= goal[state]
    return float(reached.mean()), tries / max(steps, 1)


def obstacle_report(env: FeatureTableEnv, policies: np.ndarray, starts, observed: np.ndarray, seed: int = 0,
                    met: np.ndarray | None = None) -> dict:
    """How the policies treat the scene's blocked moves, from the states the robot can be in.

    ``observed`` marks the states the learner saw and ``met`` the moves it found
    blocked (its merged memory). A model-free learner knows only the blocked
    moves it tried, so those are counted apart too.
    """
    reach = reachable_states(env, starts)
    blocked = truly_blocked(env) & reach[:, None]
    known = blocked & observed[:, None]
    tried_blocked = blocked & (met if met is not None else np.zeros_like(blocked))
    reached, tried = rollouts(env, policies, np.flatnonzero(reach & ~(env.s_obj > 0)), seed)
    return {
        "reachable_states": int(reach.sum()),
        "blocked_moves": int(blocked.sum()),
        "blocked_moves_in_observed_states": int(known.sum()),
        "blocked_probability_max_observed": float(policies[:, known].max()) if known.any() else 0.0,
        "blocked_probability_max_all": float(policies[:, blocked].max()) if blocked.any() else 0.0,
        "blocked_moves_met": int(tried_blocked.sum()),
        "blocked_probability_max_met": float(policies[:, tried_blocked].max()) if tried_blocked.any() else 0.0,
        "blocked_tries_per_step": tried,
        "reach_goal_rate": reached,
    }
