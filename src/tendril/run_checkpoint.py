"""A run's checkpoint as a learner leaves it with the gateway (PUT /runs/{id}/checkpoint), so that another
learner can take the run over where it stood (docs/protocol.md, "Failover").

It is what a learner's run directory holds (services/learner/run.py): the executions finished and the
latest consistent snapshot of those under way, each an ExecutionRecord's JSON (theta, w, feature
memories, the random stream's state, theta's history), with the run's config and the incarnation its
command ids were drawn from. ``seq`` grows with every checkpoint of the run, across learners: the
gateway keeps the newest only.

The gateway reads the envelope (who sends it, for which run, which seq) and stores the bytes; the learner
that takes the run over reads the records back through ExecutionRecord, which checks them again.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from .wire import RUN_ID_PATTERN, LearnerId, RobotId, parse_bounded

# The registry's bound too (services/api/storage): a run of about 10^5 iterations x executions fits,
# theta's history being most of it. A larger run still resumes from its own disk, not elsewhere.
MAX_CHECKPOINT_BYTES = 16 * 1024 * 1024
MAX_EXECUTIONS = 10_000  # RunFields.executions' bound
MAX_SEQ = 2**31 - 1  # the registry's column is a 32-bit integer on every backend
LEARNER_HEADER = "X-Tendril-Learner"  # names the learner a PUT comes from: it must be the run's assignee


class CheckpointExecution(BaseModel):
    """One execution's record (ExecutionRecord.to_dict()); ``agent`` is QAC.to_dict(), checked by the learner."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    index: StrictInt = Field(ge=0, lt=MAX_EXECUTIONS)
    start_state: StrictInt = Field(ge=0)
    robot: RobotId
    agent: dict[str, Any] | None
    history: list[list[float]]
    images: dict[str, str] = Field(default_factory=dict)
    done: bool = False


class RunCheckpoint(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    run_id: str = Field(pattern=RUN_ID_PATTERN)
    learner: LearnerId = Field(description="the learner that wrote it, the run's assignee then")
    seq: StrictInt = Field(ge=1, le=MAX_SEQ, description="greater than every earlier checkpoint's of the run")
    incarnation: StrictInt = Field(ge=0, description="the run's command ids so far: a taker starts above it")
    config: dict[str, Any] = Field(description="the learner's RunConfig, checked against the taker's own")
    done: list[CheckpointExecution] = Field(max_length=MAX_EXECUTIONS)
    live: list[CheckpointExecution] = Field(max_length=MAX_EXECUTIONS)

    def to_json(self) -> bytes:
        return self.model_dump_json().encode()


def parse_checkpoint(data: bytes) -> RunCheckpoint:
    """Decode a checkpoint, its size checked before it is parsed; InputError says why not."""
    return parse_bounded(RunCheckpoint, data, MAX_CHECKPOINT_BYTES, "run checkpoint")


def progress(executions: list[CheckpointExecution], iterations: int) -> int:
    """Iterations a set of records stands for: a finished execution counts whole, one under way its agent's."""
    return sum(iterations if e.done else int((e.agent or {}).get("iteration", 0)) for e in executions)
