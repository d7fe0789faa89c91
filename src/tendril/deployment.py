"""Using a stored policy: follow it from where the robot is until the goal is in view.

The policy's theta is fixed; its memory keeps learning what the robot shows
(a newly seen state, a move found blocked), since that is knowledge of the
scene, not a change of policy. Works against anything with the shape of
``step(action) -> (state, valid, I_avg, S_obj)``: the robot over Zenoh, or an
offline feature table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tendril.core.features import FeatureMemory
from tendril.core.lattice import Lattice
from tendril.core.policy import sample_action
from tendril.core.qac import state_policy
from tendril.core.rewards import sees_goal

Step = Callable[[int], tuple[int, bool, float, float]]


@dataclass
class Episode:
    start: int
    path: list[int] = field(default_factory=list)
    reached: bool = False

    @property
    def steps(self) -> int:
        return len(self.path) - 1


def follow_policy(lattice: Lattice, theta, memory: FeatureMemory, start: int, start_features: tuple[float, float],
                  step: Step, rng: np.random.Generator, max_steps: int = 200) -> Episode:
    """Sample actions from pi_theta until a state that sees the goal (or ``max_steps``)."""
    theta = np.asarray(theta, np.float64)
    state, (i_avg, s_obj) = start, start_features
    episode = Episode(start, [start])
    for _ in range(max_steps + 1):
        memory.seen[state], memory.i_avg[state], memory.s_obj[state] = True, i_avg, s_obj
        if sees_goal(s_obj):
            episode.reached = True
            return episode
        if len(episode.path) > max_steps:
            break
        probs, _ = state_policy(lattice, memory, theta, state)
        action = int(sample_action(probs, rng.random()))
        next_state, valid, i_avg, s_obj = step(action)
        if not valid and lattice.neighbours[state, action] >= 0:
            memory.blocked[state, action] = True
        state = next_state
        episode.path.append(state)
    return episode
