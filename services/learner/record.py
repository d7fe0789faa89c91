"""An execution's record: what a run directory keeps of one execution, typed.

``done-<k>.json`` holds the record of execution k once it has finished, and
``live.json`` the latest records of those under way (run.py). The JSON is as
it always was: ``to_dict`` gives back, key for key and in the same order, what
``from_dict`` read, so a run checkpointed before this module resumes as it is.
The agent's own checkpoint is QAC.to_dict(); AgentRecord names its fields, and
QAC.from_dict resumes from its ``to_dict()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from tendril.core.features import FeatureMemory
from tendril.core.qac import QAC


@dataclass(frozen=True)
class AgentRecord:
    """An agent's checkpoint (QAC.to_dict(), JSON values): where it is, what it learnt, its random stream."""

    state: int
    action: int
    iteration: int
    theta: list[float]
    w: list[float]
    memory: dict[str, list]  # FeatureMemory.to_dict()
    rng: dict  # the bit generator's state
    convergence: dict | None = None  # Convergence's fields, when the run stops executions that converged

    @classmethod
    def of(cls, agent: QAC) -> AgentRecord:
        return cls.from_dict(agent.to_dict())

    @classmethod
    def from_dict(cls, data: dict) -> AgentRecord:
        return cls(**data)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def feature_memory(self) -> FeatureMemory:
        return FeatureMemory.from_dict(self.memory)

    @property
    def converged_at(self) -> int | None:
        """The iteration the agent's policy was still from, when it converged (patience); else None."""
        return None if self.convergence is None else self.convergence["converged_at"]


@dataclass(frozen=True)
class ExecutionRecord:
    """One execution of a run: which it is, on which robot, its agent and theta's history.

    ``agent`` is None only in the record of an execution that has not started.
    """

    index: int
    start_state: int
    robot: str
    agent: AgentRecord | None
    history: list[list[float]]  # theta after each iteration, the start's first
    images: dict[str, str] = field(default_factory=dict)  # state name -> base64 PNG of its first view
    done: bool = False

    @classmethod
    def from_dict(cls, data: dict) -> ExecutionRecord:
        agent = data["agent"]
        return cls(index=int(data["index"]), start_state=data["start_state"], robot=data["robot"],
                   agent=None if agent is None else AgentRecord.from_dict(agent), history=data["history"],
                   images=dict(data.get("images", {})), done=data["done"])

    def to_dict(self) -> dict:
        return {"index": self.index, "start_state": self.start_state, "robot": self.robot,
                "agent": None if self.agent is None else self.agent.to_dict(), "history": list(self.history),
                "images": dict(self.images), "done": self.done}

    @property
    def final(self) -> AgentRecord:
        """The agent of a finished execution (a run's results)."""
        if self.agent is None:
            raise ValueError(f"execution {self.index} has no agent: it never started")
        return self.agent

    def theta_history(self) -> np.ndarray:
        """(iterations + 1, n_features): 3, or 4 with the centring feature."""
        return np.asarray(self.history)
