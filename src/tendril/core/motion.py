"""Uncertain transitions (Sec. IV: "relax the guarantee of expected state transition").

The paper assumes every move reaches its target. ``Motion`` (core/scenario.py)
relaxes that: a move that the lattice and the obstacles allow may still

* **fail**: the robot stays where it was (a tendon that did not pull far enough);
* **slip**: it lands on a lattice neighbour of the target instead (it overshot or
  drifted sideways): one of the states one non-stay action from the target, other
  than the start, that the robot may move into from the target.

One uniform number picks the outcome (fail below ``fail_probability``, slip in
the next ``slip_probability``), a second picks the slip's landing among the
candidates in state order. Both come from ``SeedSequence([motion.seed, key])``,
where ``key`` is a step key: the learner sends ``step_key(seed, execution,
iteration)`` with each step, so a step draws the same outcome however often the
link made it be sent, after a resume, and in the offline trainer (``MotionEnv``),
which is how the pipeline equals the offline trainer bit for bit with motion on.
Pure: no clock, no I/O (the robot service sleeps ``duration_s``, not this module).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from .lattice import OFF_LATTICE, Lattice
from .scenario import Motion

Outcome = Literal["reached", "failed", "slipped"]
KEY_BITS = 63  # a step key fits a JSON integer the wire accepts (0 .. 2**63 - 1)
_UNIT = 2.0 ** -53


def step_key(seed: int, execution: int, iteration: int) -> int:
    """The draw key of one step: fixed by the run's (seed, execution) and the agent's iteration alone."""
    words = np.random.SeedSequence([seed, execution, 2, iteration]).generate_state(2, np.uint32)
    return int((int(words[0]) << 32 | int(words[1])) >> (64 - KEY_BITS))


def motion_uniforms(motion_seed: int, key: int) -> tuple[float, float]:
    """The two uniform numbers in [0, 1) of the step with this key: (outcome, landing)."""
    words = np.random.SeedSequence([motion_seed, key]).generate_state(2, np.uint64)
    return float(int(words[0]) >> 11) * _UNIT, float(int(words[1]) >> 11) * _UNIT


def slip_candidates(lattice: Lattice, here: int, target: int) -> list[tuple[int, int]]:
    """(action from the target, state) of every lattice neighbour of ``target`` a slip may land on.

    One non-stay action from the target, on the lattice (wrapping bending planes
    included), neither the target nor the start (a slip back to the start would be
    a failure). In state order, each state once.
    """
    found: dict[int, int] = {}
    for action in np.flatnonzero(~lattice.stay_actions):
        state = int(lattice.neighbours[target, action])
        if state not in (OFF_LATTICE, target, here) and state not in found:
            found[state] = int(action)
    return [(a, s) for s, a in sorted(found.items())]


def resolve_move(motion: Motion, uniforms: tuple[float, float], here: int, target: int,
                 landings: Sequence[int]) -> tuple[int, Outcome]:
    """The state a commanded move from ``here`` to ``target`` actually reaches, and how.

    ``landings``: the slip candidates the robot may enter from the target (see
    ``slip_candidates``, less those an obstacle blocks); with none, a slip reaches
    the target after all.
    """
    u_outcome, u_landing = uniforms
    if u_outcome < motion.fail_probability:
        return here, "failed"
    if u_outcome < motion.fail_probability + motion.slip_probability and landings:
        return int(landings[min(int(u_landing * len(landings)), len(landings) - 1)]), "slipped"
    return target, "reached"


class MotionEnv:
    """An offline environment (``FeatureTableEnv``) whose moves follow ``motion``, as the robot's do.

    It draws with the same step keys as the remote learner: execution ``executions[n]``
    of ``seed``, iteration = the number of steps taken so far (one ``step`` call per
    iteration, as ``train_vectorized`` makes them). A slip lands only where the table
    lets the robot move from the target (``env.targets``), as the scene checks it.
    """

    def __init__(self, env, motion: Motion, seed: int, executions: Sequence[int]) -> None:
        self.env, self.motion, self.seed = env, motion, seed
        self.lattice: Lattice = env.lattice
        self.executions = list(executions)
        self.iteration = 0
        self.outcomes: dict[Outcome, int] = {"reached": 0, "failed": 0, "slipped": 0}
        self._landings: dict[tuple[int, int], list[int]] = {}

    def features(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.env.features(states)

    def centre_distances(self, states: np.ndarray) -> np.ndarray:
        """The wrapped table's C (the centring feature's cue): motion changes where, not what is seen."""
        return self.env.centre_distances(states)

    def step(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next states, valid), with each allowed move resolved by its own draw."""
        states = np.asarray(states)
        next_states, valid = self.env.step(states, np.asarray(actions))
        moving = np.flatnonzero(valid & (next_states != states))
        for n in moving:
            here, target = int(states[n]), int(next_states[n])
            key = step_key(self.seed, self.executions[n], self.iteration)
            reached, outcome = resolve_move(self.motion, motion_uniforms(self.motion.seed, key), here, target,
                                            self.landings(here, target))
            next_states[n] = reached
            self.outcomes[outcome] += 1
        self.iteration += 1
        return next_states, valid

    def landings(self, here: int, target: int) -> list[int]:
        cached = self._landings.get((here, target))
        if cached is None:
            cached = allowed_landings(self.lattice, here, target,
                                      lambda action, _state: self.env.targets[target, action] != OFF_LATTICE)
            self._landings[(here, target)] = cached
        return cached


def allowed_landings(lattice: Lattice, here: int, target: int, allowed: Callable[[int, int], bool]) -> list[int]:
    """The slip candidates ``allowed(action from the target, state)`` accepts, in state order."""
    return [state for action, state in slip_candidates(lattice, here, target) if allowed(action, state)]
