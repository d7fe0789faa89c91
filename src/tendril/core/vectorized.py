"""Algorithm 1 for N independent executions in lock-step.

Each execution keeps its own random stream (``execution_rng``), memory, theta
and w, and goes through exactly the arithmetic of the one-execution loop in
qac.py, so per seed it ends with the same theta and w, bit for bit, with the
paper's three features or with the centring feature dC as a fourth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .features import FeatureMemory, state_action_features
from .lattice import Lattice
from .policy import (
    actor_update,
    critic_update,
    critic_value,
    sample_action,
    score_function,
    softmax_policy,
    stay_weight,
    td_error,
)
from .qac import Progress, execution_rng, policy_table
from .rewards import centring_reward, reward
from .scenario import Learning


@dataclass
class VectorResult:
    theta: np.ndarray  # (N, F) final, F = len(learning.features): 3, or 4 with dC
    w: np.ndarray  # (N, F) final
    theta_history: np.ndarray  # (T + 1, N, F)
    memory: FeatureMemory  # batch (N,)
    states: np.ndarray  # (N,) final state
    converged_at: np.ndarray  # (N,) iteration of convergence, -1 if never (or no exit condition)

    def policy_tables(self, lattice: Lattice) -> np.ndarray:
        """Each execution's final policy, (N, n_states, n_actions)."""
        return policy_table(lattice, self.memory, self.theta)


def train_vectorized(
    lattice: Lattice,
    env,
    learning: Learning,
    seed: int,
    start_states: Sequence[int],
    executions: Sequence[int] | None = None,
    iterations: int | None = None,
    patience: int | None = None,
    tolerance: float = 1e-3,
    theta0: np.ndarray | None = None,
    progress: Progress | None = None,
) -> VectorResult:
    """Run N executions of Algorithm 1 on ``env`` (anything with ``step`` and ``features``, and
    ``centre_distances`` when ``learning.features`` names "dC")."""
    s = np.asarray(start_states, dtype=np.int64)
    n = len(s)
    executions = list(range(n)) if executions is None else list(executions)
    steps = learning.iterations if iterations is None else iterations
    # One uniform number per action drawn: line 3 once, then line 6 each iteration.
    u = np.stack([execution_rng(seed, e).random(steps + 1) for e in executions])
    rows = np.arange(n)
    memory = FeatureMemory.empty(lattice, (n,), centring=learning.centring)
    stay, hp = lattice.stay_actions, learning
    k = memory.n_features

    # Phi(s, .) of every state, per execution. It changes only when memory
    # does (a first visit, a changed image, a blocked move), so it is
    # recomputed then, for the executions concerned, instead of every step.
    all_states = np.arange(lattice.n_states)
    phi_all = np.zeros((n, lattice.n_states, lattice.n_actions, k))
    factor_all = np.ones((n, lattice.n_states, lattice.n_actions))

    def refresh(which: np.ndarray) -> None:
        if which.any():
            sub = FeatureMemory(*(x[which] for x in memory.arrays()))
            spread = FeatureMemory(*(np.repeat(x[:, None], lattice.n_states, axis=1) for x in sub.arrays()))
            states = np.broadcast_to(all_states, (len(sub.seen), lattice.n_states))
            phi_all[which] = state_action_features(lattice, spread, states)
            factor_all[which] = stay_weight(stay, sub.s_obj)

    def remember(states: np.ndarray) -> np.ndarray:
        i_avg, s_obj = env.features(states)
        changed = ~memory.seen[rows, states] | (memory.i_avg[rows, states] != i_avg) | (
            memory.s_obj[rows, states] != s_obj)
        memory.seen[rows, states] = True
        memory.i_avg[rows, states] = i_avg
        memory.s_obj[rows, states] = s_obj
        if memory.centre is not None:
            centre = env.centre_distances(states)
            changed |= memory.centre[rows, states] != centre
            memory.centre[rows, states] = centre
        return changed

    def policy(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi = phi_all[rows, states]
        return softmax_policy(phi, theta, factor_all[rows, states]), phi

    start_theta = np.asarray(hp.theta0 if theta0 is None else theta0, np.float64)
    if start_theta.shape[-1:] != (k,):
        raise ValueError(f"theta0 has {start_theta.shape[-1:]} components; learning.features names {k}")
    theta = np.broadcast_to(start_theta, (n, k)).copy()
    w = np.broadcast_to(np.asarray(hp.w0, np.float64), (n, k)).copy()
    refresh(remember(s))
    a = sample_action(policy(s)[0], u[:, 0])
    history = np.empty((steps + 1, n, k))
    history[0] = theta
    active = np.ones(n, bool)
    converged_at = np.full(n, -1)
    still = np.zeros(n, np.int64)
    last_table = policy_table(lattice, memory, theta) if patience else None

    for t in range(1, steps + 1):
        s_next, valid = env.step(s, a)
        s_obj_before = memory.s_obj[rows, s]
        centre_before = None if memory.centre is None else memory.centre[rows, s]
        changed = remember(s_next)
        if not valid.all():  # a move the lattice allows but the robot refused: remember it
            hit = ~valid & (lattice.neighbours[s, a] >= 0) & ~memory.blocked[rows, s, a]
            memory.blocked[rows[hit], s[hit], a[hit]] = True
            changed |= hit
        refresh(changed)
        r = reward(valid, s_next != s, s_obj_before, memory.s_obj[rows, s_next])
        if centre_before is not None:  # Sec. IV.A: reward centring the goal
            r = r + centring_reward(centre_before, memory.centre[rows, s_next])
        probs_here, phi_here = policy(s)
        probs_next, phi_next = policy(s_next)
        a_next = sample_action(probs_next, u[:, t])
        phi_sa = phi_here[rows, a]
        q_here, q_next = critic_value(np.stack([phi_sa, phi_next[rows, a_next]]), w)
        delta = td_error(r, hp.gamma, q_next, q_here)
        new_theta = actor_update(theta, hp.alpha, score_function(phi_sa, phi_here, probs_here), q_here)
        new_w = critic_update(w, hp.beta, delta, phi_sa)
        if patience:  # converged executions stand still, as the loop stops
            keep = active[:, None]
            theta, w = np.where(keep, new_theta, theta), np.where(keep, new_w, w)
            s, a = np.where(active, s_next, s), np.where(active, a_next, a)
            table = policy_table(lattice, memory, theta)
            calm = np.abs(table - last_table).max(axis=(-2, -1)) < tolerance
            last_table = table
            still = np.where(calm, still + 1, 0)
            newly = active & (still >= patience)
            converged_at[newly] = t
            active &= ~newly
        else:
            theta, w, s, a = new_theta, new_w, s_next, a_next
        history[t] = theta
        if progress is not None:
            progress(t, steps)
        if patience and not active.any():
            history = history[: t + 1]
            break
    return VectorResult(theta, w, history, memory, s, converged_at)
