"""Table I's two readings of a run's final policies (docs/interpretation.md, "The table").

pi_theta(a|s) needs Phi(s, a): the features of s and of its neighbours. An
execution's memory holds only the states it visited, so a final policy can be
read two ways:

- ``scene_tables``: every state's features as the run observed them, all its
  executions together (in Table I's protocol every state starts ten of them,
  so all are known). This is the policy as a function of the world, what a
  robot that deploys theta meets; the paper's Table I reads this way.
- ``memory_tables``: each execution's own memory for the neighbours, and s's
  own features as the robot sees them on being in s.
"""

from __future__ import annotations

import numpy as np

from .features import FeatureMemory
from .lattice import Lattice
from .qac import policy_table


def stack_memories(memories: list[FeatureMemory]) -> FeatureMemory:
    """One memory per execution as one memory with a leading batch axis."""
    return FeatureMemory(*(np.stack(arrays) for arrays in zip(*(m.arrays() for m in memories), strict=True)))


def merged_memory(memories: list[FeatureMemory] | FeatureMemory) -> FeatureMemory:
    """What the executions together observed (features agree across executions of one scene).

    A state's features come from the first execution that saw it; a move is
    blocked if any execution found it so.
    """
    batch = memories if isinstance(memories, FeatureMemory) else stack_memories(memories)
    seen = batch.seen.reshape(-1, batch.seen.shape[-1])
    first = np.argmax(seen, axis=0)  # 0 where nobody saw the state: masked by ``seen`` below
    columns = np.arange(seen.shape[-1])

    def pick(values: np.ndarray) -> np.ndarray:
        return values.reshape(seen.shape)[first, columns].copy()

    blocked = batch.blocked.reshape(-1, *batch.blocked.shape[-2:]).any(axis=0)
    centre = None if batch.centre is None else pick(batch.centre)
    return FeatureMemory(seen.any(axis=0), pick(batch.i_avg), pick(batch.s_obj), blocked, centre)


def scene_tables(lattice: Lattice, memory: FeatureMemory, theta: np.ndarray) -> np.ndarray:
    """Each execution's final policy on the run's merged observations, (N, n_states, n_actions)."""
    return policy_table(lattice, merged_memory(memory), np.asarray(theta))


def memory_tables(lattice: Lattice, memory: FeatureMemory, theta: np.ndarray) -> np.ndarray:
    """Each execution's final policy on its own memory, with each state's own features as seen there."""
    merged = merged_memory(memory)
    here = (merged.i_avg, merged.s_obj) + (() if merged.centre is None else (merged.centre,))
    return policy_table(lattice, memory, theta, here=here)
