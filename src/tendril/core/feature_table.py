"""The feature-table file and the offline environment that replays it.

Format (the one every tool reads and writes)::

    {"states": ["S1", ...], "I_avg": [...], "S_obj": [...],
     "blocked": [[state_index, action_index], ...],   # optional, 0-based
     "C": [...]}   # optional: the goal's distance from the image centre (features.centre_distance)

The environment is vectorised: it steps N executions at once and yields, per
execution, the new state, whether the move was valid and the new state's
features, which is all a model-free learner may see.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .lattice import OFF_LATTICE, Lattice



class FeatureTable(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    states: list[str] = Field(min_length=1)
    I_avg: list[float]
    S_obj: list[float]
    blocked: list[tuple[int, int]] = Field(default_factory=list)
    source: str | None = Field(None, description="where the features came from (free text)")
    # Left out of a dump when absent, so a table without it is written as it always was.
    C: list[float] | None = Field(None, exclude_if=lambda c: c is None,
                                  description="per state, the goal's distance from the image centre / half-diagonal "
                                              "(1 where no goal is seen): needed for the centring feature dC")

    @model_validator(mode="after")
    def _consistent(self) -> FeatureTable:
        n = len(self.states)
        for name in ("I_avg", "S_obj") + (() if self.C is None else ("C",)):
            values = getattr(self, name)
            if len(values) != n:
                raise ValueError(f"{name} has {len(values)} values for {n} states")
            bad = [i for i, v in enumerate(values) if not 0.0 <= v <= 1.0]
            if bad:
                raise ValueError(f"{name} must lie in [0, 1]; not so at state indices {bad[:5]}")
        if len(set(self.states)) != n:
            raise ValueError("state names must be distinct")
        bad_blocked = [b for b in self.blocked if not 0 <= b[0] < n or b[1] < 0]
        if bad_blocked:
            raise ValueError(f"blocked entries {bad_blocked[:5]} name no state (0-based, 0..{n - 1})")
        return self

    def check_against(self, lattice: Lattice) -> None:
        """Raise ValueError unless this table describes ``lattice``."""
        if self.states != lattice.state_names:
            raise ValueError(
                f"the table's {len(self.states)} states do not match the lattice's {lattice.n_states} (S1..S{lattice.n_states})"
            )
        bad = [b for b in self.blocked if b[1] >= lattice.n_actions]
        if bad:
            raise ValueError(f"blocked entries {bad[:5]} name actions beyond 0..{lattice.n_actions - 1}")


class FeatureTableEnv:
    """N executions on a recorded feature table, stepped in lock-step."""

    def __init__(self, lattice: Lattice, table: FeatureTable, forbidden_states: list[int] | None = None):
        table.check_against(lattice)
        self.lattice = lattice
        self.i_avg = np.asarray(table.I_avg, dtype=np.float64)
        self.s_obj = np.asarray(table.S_obj, dtype=np.float64)
        self.centre = None if table.C is None else np.asarray(table.C, dtype=np.float64)
        targets = lattice.neighbours.copy()
        self.reason = np.where(targets == OFF_LATTICE, "limit", "").astype(object)
        for s, a in table.blocked:
            if targets[s, a] != OFF_LATTICE:
                targets[s, a] = OFF_LATTICE
                self.reason[s, a] = "collision"
        for s in forbidden_states or []:
            entering = (lattice.neighbours == s) & ~lattice.stay_actions[None, :]
            targets[entering] = OFF_LATTICE
            self.reason[entering] = "virtual"
        self.targets = targets

    def features(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.i_avg[states], self.s_obj[states]

    def centre_distances(self, states: np.ndarray) -> np.ndarray:
        """C of each state (the centring feature's cue); ValueError for a table that has none."""
        if self.centre is None:
            raise ValueError("this feature table has no C (the goal's centre distance), which learning.features "
                             "'dC' needs: `tendril experiment centring --out DIR` writes the scene's table with C")
        return self.centre[states]

    def step(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next states, valid): an invalid move leaves the robot where it was."""
        target = self.targets[states, actions]
        valid = target != OFF_LATTICE
        return np.where(valid, target, states), valid
