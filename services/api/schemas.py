"""Request and response bodies of the REST API (the policy itself is tendril.policy_file.PolicyFile)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, field_validator

from tendril.files import builtin_scenarios
from tendril.policy_file import PolicyFile, Theta
from tendril.wire import BoundedRun, RobotId, RunFields

# Aliases start with a letter so that no alias can be mistaken for a numeric id.
AliasName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_.-]{0,63}$")]
ScenarioName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_.-]{1,200}$")]
TagName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:=/-]{0,99}$")]
MAX_ID = 2**63 - 1  # SQLite integers are signed 64-bit
PolicyId = Annotated[int, Field(ge=1, le=MAX_ID)]
RESERVED_ALIASES = ("latest",)  # kept by the registry itself

# interrupted: its learner stopped with it under way; stale: no report for api_run_stale_s (both may resume)
RunStatus = Literal["queued", "running", "interrupted", "stale", "succeeded", "failed", "cancelled"]


class ApiModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Error(ApiModel):
    detail: str = Field(description="what went wrong, in words")
    errors: list[str] = Field(default_factory=list, description="one line per invalid field, when the body was invalid")


class Health(ApiModel):
    status: Literal["ok"]
    version: str
    policies: int
    writes: Literal["token", "insecure", "disabled"]


class PolicySummary(ApiModel):
    id: int
    scenario: str
    robot: str = Field(description="the robots the policy was trained on, sorted, comma-separated")
    version: int = Field(description="1, 2, ... per (scenario, robot)")
    checksum: str = Field(description="sha256 of the stored JSON (GET .../download), as 'sha256:<hex>'")
    run_id: str
    created_at: datetime
    tags: list[str]
    aliases: list[str] = Field(description="aliases of the policy's scenario that point to it")


class PolicyDetail(PolicySummary):
    policy: PolicyFile


class PolicyCreated(ApiModel):
    id: int
    version: int
    checksum: str
    created: bool = Field(description="false when an identical policy was already stored (idempotent re-upload)")


class PolicyList(ApiModel):
    policies: list[PolicySummary]


class ThetaHistory(ApiModel):
    components: list[str] = Field(description="what each theta coefficient weighs")
    theta: Theta = Field(description="3 components, or 4 when the policy learnt the centring feature dC")
    theta_history: list[Theta] = Field(
        description="mean theta over the run's executions, at most 2000 points (downsampled, first and last kept)")
    iterations: list[int] = Field(description="the iteration of each point of theta_history")


class TagsRequest(ApiModel):
    tags: list[TagName] = Field(min_length=1, max_length=100)


class Tags(ApiModel):
    tags: list[str]


class AliasRequest(ApiModel):
    policy_id: PolicyId


class Alias(ApiModel):
    scenario: str
    alias: str
    policy_id: int


class AliasList(ApiModel):
    aliases: list[Alias]


class RunSpec(ApiModel, RunFields):
    """What a run asks a learner for, as stored with the run: the run's fields (tendril.wire.RunFields,
    which the learner's TrainJob shares), its scenario by name and a warm start. By the time a
    dispatcher sees it, warm_start is a policy id."""

    scenario: str = Field(description="a built-in scenario", json_schema_extra={"enum": builtin_scenarios()})
    warm_start: PolicyId | AliasName | None = Field(
        None, description="start from this policy's theta: a policy id, or an alias in this run's scenario")

    @field_validator("scenario")
    @classmethod
    def _known_scenario(cls, name: str) -> str:
        known = builtin_scenarios()
        if name not in known:
            raise ValueError(f"unknown scenario {name!r}; a run needs a built-in one: {', '.join(known)}")
        return name


class RunRequest(RunSpec, BoundedRun):
    """The body of POST /runs: a RunSpec of at most MAX_RUN_STEPS iterations x executions (tendril.wire.BoundedRun,
    the learner's bound too). Runs stored before the bound read back as RunSpec, as they were asked."""


class Progress(ApiModel):
    iteration: int
    total: int


class Run(ApiModel):
    id: str
    status: RunStatus
    request: RunSpec
    progress: Progress
    policy_id: int | None = Field(description="the policy the run produced, linked when its learner reports success")
    error: str | None
    created_at: datetime
    started_at: datetime | None = Field(description="the first progress report")
    finished_at: datetime | None
    learner: str | None = Field(None, description="the learner the run is assigned to; only its reports count")
    queued_reason: str | None = Field(None, description="why a queued run waits (its robots are held, no learner "
                                                        "is alive), else null")


class RunList(ApiModel):
    runs: list[Run]


class CheckpointStored(ApiModel):
    run_id: str
    seq: int = Field(description="the seq of the checkpoint the gateway now keeps for the run")
    stored: bool = Field(description="false when the gateway had one as new already (it keeps the newest)")



class RunTheta(ApiModel):
    components: list[str] = Field(description="what each theta coefficient weighs")
    theta: Theta | None = Field(description="the newest point: the run's mean theta now (3 or 4 components)")
    theta_history: list[Theta] = Field(
        description="mean theta over the run's executions as its learner reported it while training, oldest first: "
                    "at most 500 points, thinned evenly as the run goes on (the newest is always kept)")
    iterations: list[int] = Field(description="the iteration of each point, counted over all executions")
