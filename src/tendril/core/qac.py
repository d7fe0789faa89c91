"""Algorithm 1 (QAC) for one execution, readable top to bottom.

The agent is driven one transition at a time, so the same object serves the
offline loop below and the remote learner, which waits for images over a
delayed link between two calls. It is model-free: all it is told of the world
is, after each action, the new state, whether the move was valid and the new
state's image features (with ``learning.features`` naming "dC", its goal's
distance from the image centre too, Sec. IV.A).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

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
from .rewards import centring_reward, reward
from .scenario import Learning

# How every long piece of work reports: progress(done, total), in iterations or steps.
Progress = Callable[[int, int], None]


def execution_rng(seed: int, execution: int = 0) -> np.random.Generator:
    """The random stream of one execution: reproducible from (seed, execution) alone."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, execution])))


def default_start(seed: int, execution: int, n_states: int) -> int:
    """A start state drawn from (seed, execution) alone, apart from the action stream."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, execution, 1])))
    return int(rng.integers(n_states))


@dataclass
class Convergence:
    """Sec. III.C's optional exit: stop once the policy has not changed for ``patience`` iterations."""

    patience: int
    tolerance: float = 1e-3
    still: int = 0
    converged_at: int | None = None
    last_table: np.ndarray | None = None


@dataclass
class QAC:
    lattice: Lattice
    learning: Learning
    rng: np.random.Generator
    state: int
    memory: FeatureMemory
    theta: np.ndarray = field(default=None)  # type: ignore[assignment]
    w: np.ndarray = field(default=None)  # type: ignore[assignment]
    action: int = -1
    iteration: int = 0
    convergence: Convergence | None = None

    @classmethod
    def start(cls, lattice: Lattice, learning: Learning, rng: np.random.Generator, state: int,
              i_avg: float, s_obj: float, theta0=None, convergence: Convergence | None = None,
              centre: float | None = None) -> QAC:
        """Lines 2 and 3: initialise s and theta, sample a ~ pi_theta(s, .).

        ``centre`` is C of the start state (features.centre_distance), needed
        exactly when ``learning.features`` names "dC".
        """
        memory = FeatureMemory.empty(lattice, centring=learning.centring)
        agent = cls(lattice, learning, rng, state, memory, convergence=convergence)
        agent.theta = np.array(learning.theta0 if theta0 is None else theta0, dtype=np.float64)
        if agent.theta.shape != (len(learning.features),):
            raise ValueError(f"theta0 has {agent.theta.size} components; "
                             f"learning.features names {len(learning.features)}")
        agent.w = np.array(learning.w0, dtype=np.float64)
        agent._remember(state, i_avg, s_obj, centre)
        agent.action = agent._sample(state)
        return agent

    def observe(self, next_state: int, valid: bool, i_avg: float, s_obj: float, centre: float | None = None) -> None:
        """Lines 5 to 10 for the pending action, given what the robot reported (``centre``: as in start)."""
        s, a, lat, hp = self.state, self.action, self.lattice, self.learning
        # Line 5: the transition and its reward (Eq. 1), learned from the observation.
        s_obj_before = self.memory.s_obj[s]
        centre_before = None if self.memory.centre is None else self.memory.centre[s]
        self._remember(next_state, i_avg, s_obj, centre)
        if not valid and lat.neighbours[s, a] >= 0:
            self.memory.blocked[s, a] = True
        r = reward(valid, next_state != s, s_obj_before, s_obj)
        if centre_before is not None:  # Sec. IV.A: reward centring the goal
            r = r + centring_reward(centre_before, self.memory.centre[next_state])
        # Line 6: a' ~ pi_theta(s', .), with theta before this iteration's update.
        probs_here, phi_here = self._policy(s)
        a_next = self._sample(next_state)
        phi_next = state_action_features(lat, self.memory, np.asarray(next_state))
        # Line 7: the TD error of the linear critic (Eq. 6).
        phi_sa = phi_here[a]
        q_here = critic_value(phi_sa, self.w)
        delta = td_error(r, hp.gamma, critic_value(phi_next[a_next], self.w), q_here)
        # Line 8: the actor follows the score function (Eq. 5) weighted by the critic.
        self.theta = actor_update(self.theta, hp.alpha, score_function(phi_sa, phi_here, probs_here), q_here)
        # Line 9: the critic follows the TD error.
        self.w = critic_update(self.w, hp.beta, delta, phi_sa)
        # Line 10.
        self.state, self.action = int(next_state), int(a_next)
        self.iteration += 1
        self._track_convergence()

    @property
    def done(self) -> bool:
        return self.iteration >= self.learning.iterations or (
            self.convergence is not None and self.convergence.converged_at is not None
        )

    def policy_table(self) -> np.ndarray:
        """pi(a|s) for every state under the current theta and memory, (n_states, n_actions)."""
        return policy_table(self.lattice, self.memory, self.theta)

    def to_dict(self) -> dict:
        """Everything needed to resume exactly: a checkpoint (JSON-safe)."""
        conv = self.convergence
        return {
            "state": self.state,
            "action": self.action,
            "iteration": self.iteration,
            "theta": self.theta.tolist(),
            "w": self.w.tolist(),
            "memory": self.memory.to_dict(),
            "rng": self.rng.bit_generator.state,
            "convergence": None if conv is None else {
                "patience": conv.patience, "tolerance": conv.tolerance, "still": conv.still,
                "converged_at": conv.converged_at,
                "last_table": None if conv.last_table is None else conv.last_table.tolist(),
            },
        }

    @classmethod
    def from_dict(cls, lattice: Lattice, learning: Learning, data: dict) -> QAC:
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = data["rng"]
        conv = data.get("convergence")
        convergence = None if conv is None else Convergence(
            conv["patience"], conv["tolerance"], conv["still"], conv["converged_at"],
            None if conv["last_table"] is None else np.asarray(conv["last_table"]),
        )
        return cls(lattice, learning, rng, int(data["state"]), FeatureMemory.from_dict(data["memory"]),
                   np.asarray(data["theta"], np.float64), np.asarray(data["w"], np.float64),
                   int(data["action"]), int(data["iteration"]), convergence)

    def _policy(self, state: int) -> tuple[np.ndarray, np.ndarray]:
        return state_policy(self.lattice, self.memory, self.theta, state)

    def _sample(self, state: int) -> int:
        probs, _ = self._policy(state)
        return int(sample_action(probs, self.rng.random()))

    def _remember(self, state: int, i_avg: float, s_obj: float, centre: float | None) -> None:
        if (centre is None) != (self.memory.centre is None):
            raise ValueError("an observation carries the goal's centre distance exactly when learning.features "
                             f"names 'dC' (features {list(self.learning.features)}, centre {centre})")
        self.memory.seen[state] = True
        self.memory.i_avg[state] = i_avg
        self.memory.s_obj[state] = s_obj
        if centre is not None:
            self.memory.centre[state] = centre

    def _track_convergence(self) -> None:
        conv = self.convergence
        if conv is None or conv.converged_at is not None:
            return
        table, previous = self.policy_table(), conv.last_table
        conv.last_table = table
        if previous is not None and np.abs(table - previous).max() < conv.tolerance:
            conv.still += 1
            if conv.still >= conv.patience:
                conv.converged_at = self.iteration
        else:
            conv.still = 0


def state_policy(lattice: Lattice, memory: FeatureMemory, theta: np.ndarray, state: int) -> tuple[np.ndarray, np.ndarray]:
    """pi(. | state) (Eq. 4 with Eq. 9) and Phi(state, .) (Eq. 8) for one execution's memory."""
    phi = state_action_features(lattice, memory, np.asarray(state))
    return softmax_policy(phi, theta, stay_weight(lattice.stay_actions, memory.s_obj[state])), phi


def policy_table(lattice: Lattice, memory: FeatureMemory, theta: np.ndarray,
                 here: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """pi(a|s) for every state, (..., n_states, n_actions), for a memory of any batch shape.

    ``here`` is (I_avg, S_obj) of every state as the robot sees it on being
    there, (n_states,) each, and C third when the memory has it: the policy in state s then uses s's own features
    even where the execution never visited s (docs/interpretation.md, "the
    table"), and the memory for its neighbours. Without it, an unvisited
    state's moves all count as no change.
    """
    n = lattice.n_states
    batch = memory.seen.shape[:-1]

    def per_state(x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(x[..., None, :] if x.ndim == len(batch) + 1 else x[..., None, :, :],
                               batch + (n,) + x.shape[len(batch):])

    spread = FeatureMemory(*(per_state(x) for x in memory.arrays()))
    s_obj_here = memory.s_obj
    if here is not None:
        diagonal = np.eye(n, dtype=bool)
        own = [np.broadcast_to(np.asarray(v, np.float64), (n,)) for v in here]
        if len(own) != 2 + (memory.centre is not None):
            raise ValueError("here gives (I_avg, S_obj), and C too exactly when the memory holds C")
        i_here, s_here = own[0], own[1]
        centre = None if memory.centre is None else np.where(diagonal, own[2][:, None], spread.centre)
        spread = FeatureMemory(spread.seen | diagonal, np.where(diagonal, i_here[:, None], spread.i_avg),
                               np.where(diagonal, s_here[:, None], spread.s_obj), spread.blocked, centre)
        s_obj_here = np.broadcast_to(s_here, batch + (n,))
    states = np.broadcast_to(np.arange(n), batch + (n,))
    phi = state_action_features(lattice, spread, states)
    return softmax_policy(phi, np.asarray(theta)[..., None, :], stay_weight(lattice.stay_actions, s_obj_here))


def train_offline(lattice: Lattice, env, learning: Learning, seed: int, execution: int, start_state: int,
                  iterations: int | None = None) -> tuple[QAC, np.ndarray]:
    """One execution on an offline environment (FeatureTableEnv); returns the agent and theta history."""
    def centre(states: np.ndarray) -> float | None:
        return float(env.centre_distances(states)) if learning.centring else None

    i0, s0 = env.features(np.asarray(start_state))
    agent = QAC.start(lattice, learning, execution_rng(seed, execution), start_state, float(i0), float(s0),
                      centre=centre(np.asarray(start_state)))
    history = [agent.theta.copy()]
    for _ in range(learning.iterations if iterations is None else iterations):
        next_state, valid = env.step(np.asarray(agent.state), np.asarray(agent.action))
        i_avg, s_obj = env.features(next_state)
        agent.observe(int(next_state), bool(valid), float(i_avg), float(s_obj), centre(next_state))
        history.append(agent.theta.copy())
    return agent, np.array(history)
