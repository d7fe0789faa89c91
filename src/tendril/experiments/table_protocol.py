"""Table I's protocol (Sec. III.B): 10 runs from each start state, the mean final policy.

Execution ``r`` starts in state ``r // runs_per_state`` and draws its random
numbers from ``execution_rng(seed, r)``, so any single run can be replayed
alone (by the one-execution loop, or by a remote learner) with equal results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendril.core.lattice import Lattice
from tendril.core.features import FeatureMemory
from tendril.core.qac import Progress
from tendril.core.scenario import Learning
from tendril.core.tables import memory_tables, scene_tables
from tendril.core.vectorized import VectorResult, train_vectorized
from tendril.paper import mean_absolute_difference, paper_table  # noqa: F401  (callers import them from here)

RUNS_PER_STATE = 10


def protocol_starts(lattice: Lattice, runs_per_state: int = RUNS_PER_STATE) -> np.ndarray:
    return np.repeat(np.arange(lattice.n_states), runs_per_state)


@dataclass
class TableResult:
    lattice: Lattice
    percent: np.ndarray  # (n_actions, n_states), mean final policy in percent: the scene reading
    final_theta: np.ndarray  # (runs, 3)
    theta_history: np.ndarray  # (T + 1, runs, 3)
    seed: int
    percent_memory: np.ndarray | None = None  # the same on each execution's own memory (core/tables.py)

    @classmethod
    def from_runs(cls, lattice: Lattice, memory: FeatureMemory, theta: np.ndarray, theta_history: np.ndarray,
                  seed: int) -> TableResult:
        """Table I both ways from the executions' final memories (batch N) and thetas (N, 3)."""
        return cls(lattice, mean_policy_percent(lattice, scene_tables(lattice, memory, theta)), theta, theta_history,
                   seed, mean_policy_percent(lattice, memory_tables(lattice, memory, theta)))

    def table_json(self) -> dict:
        data = {
            "actions": self.lattice.action_names,
            "states": self.lattice.state_names,
            "reading": "scene",
            "percent": np.round(self.percent, 4).tolist(),
        }
        if self.percent_memory is not None:
            data["percent_memory"] = np.round(self.percent_memory, 4).tolist()
        return data

    def theta_json(self) -> dict:
        return {
            "seed": self.seed,
            "runs": int(self.final_theta.shape[0]),
            "features": ["dI_avg", "dS_obj", "B"],
            "final_theta": self.final_theta.tolist(),
            "mean_theta": self.theta_history.mean(axis=1).tolist(),
            "std_theta": self.theta_history.std(axis=1).tolist(),
        }


def mean_policy_percent(lattice: Lattice, policies: np.ndarray) -> np.ndarray:
    """Mean over runs of each run's final policy, as Table I lays it out: (actions, states) in percent."""
    return policies.mean(axis=0).T * 100.0


def table_from_result(lattice: Lattice, result: VectorResult, seed: int) -> TableResult:
    return TableResult.from_runs(lattice, result.memory, result.theta, result.theta_history, seed)


def run_table_protocol(lattice: Lattice, env, learning: Learning, seed: int = 0,
                       runs_per_state: int = RUNS_PER_STATE, iterations: int | None = None,
                       progress: Progress | None = None) -> TableResult:
    result = train_vectorized(lattice, env, learning, seed, protocol_starts(lattice, runs_per_state),
                              iterations=iterations, progress=progress)
    return table_from_result(lattice, result, seed)


GOAL_STATES = (4, 8, 11)  # S5, S9, S12: the states that see the paper's goal


def table_one_structure(lattice: Lattice, percent: np.ndarray) -> dict:
    """The three properties of Table I that the paper states (Sec. III.B), measured on a table.

    stay only where the goal is seen; every move off the lattice below 0.5 %; from each state
    one step from S9 or S12, the move into it above 70 %.
    """
    percent = np.asarray(percent)
    stays = percent[lattice.stay_actions].sum(axis=0)
    into = []
    for goal in (8, 11):
        for state, action in zip(*np.nonzero(lattice.neighbours == goal)):
            if state != goal:
                into.append(float(percent[action, state]))
    return {
        "stay_states": [lattice.state_name(int(s)) for s in np.flatnonzero(stays > 0)],
        "stay_only_where_goal_seen": set(np.flatnonzero(stays > 0)) <= set(GOAL_STATES),
        "max_off_lattice_percent": float(percent[(lattice.neighbours == -1).T].max()),
        "min_into_goal_percent": min(into),
    }


def seeds_summary(lattice: Lattice, results: list[TableResult]) -> dict:
    """The distance from the paper's Table I per seed, both readings, with mean and standard deviation."""
    paper = np.asarray(paper_table()["percent"])
    distance = {}
    for reading, attr in (("scene", "percent"), ("memory", "percent_memory")):
        values = [mean_absolute_difference(getattr(r, attr), paper) for r in results if getattr(r, attr) is not None]
        distance[reading] = {"per_seed": values, "mean": float(np.mean(values)) if values else None,
                             "std": float(np.std(values)) if values else None}
    return {
        "seeds": [r.seed for r in results],
        "distance": distance,
        "structure": [table_one_structure(lattice, r.percent) for r in results],
        "mean_theta": [r.final_theta.mean(axis=0).tolist() for r in results],
    }
