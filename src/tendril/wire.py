"""The wire contract between a robot and its learner (docs/protocol.md).

Both sides import this module, so it holds everything they must agree on: the
key expressions, the JSON messages and their size limits. The link's own
messages (its settings, profiles, change message and counters) live with the
link, in tendril.link; the robot's info and the size-checked parsing of a link
change are here. It depends on pydantic only (not on zenoh), so the contract can
be used and tested without a network.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Annotated, Literal, TypeVar

from pydantic import (AfterValidator, BaseModel, ConfigDict, Discriminator, Field, StrictFloat, StrictInt, StrictStr,
                      StringConstraints, Tag, ValidationError, field_validator, model_validator)

from tendril.core.scenario import Scenario
from .errors import InputError, describe_briefly
from .files import builtin_scenarios
from .link import LINK_PROFILES, LinkChange, LinkSettings, LinkStats

DEFAULT_ROBOT_ID = "tendril-1"
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
KEY_ROOT = "tendril"

# A command is a few dozen bytes; anything far larger is garbage or an attack
# and is refused before it is parsed.
MAX_COMMAND_BYTES = 4096

# One chunk of a key expression: no '/', and none of Zenoh's wildcard or
# reserved characters ('*', '$', '#', '?'), so a robot id never widens a key.
ROBOT_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

Op = Literal["reset", "step", "goto"]
Reason = Literal["limit", "virtual", "collision"]
MoveOutcome = Literal["reached", "failed", "slipped"]  # core/motion.py's Outcome


def check_robot_id(robot: str) -> str:
    """The robot id itself, or InputError when it cannot be one chunk of a key expression."""
    if not ROBOT_ID_PATTERN.fullmatch(robot):
        raise InputError(
            f"robot id {robot!r} is not allowed: use 1 to 64 letters, digits, '_', '.' or '-',"
            " starting with a letter or digit"
        )
    return robot


@dataclass(frozen=True)
class RobotKeys:
    """The key expressions of one robot."""

    robot: str
    cmd: str  # learner -> robot: Command JSON
    camera: str  # robot -> learner: PNG, ReplyMeta JSON as attachment
    state: str  # robot -> learner: ReplyMeta or ErrorReply JSON
    info: str  # queryable: RobotInfo JSON
    link: str  # put LinkChange JSON, or query it (with a LinkChange payload to change it)


ALL_ROBOTS_INFO = f"{KEY_ROOT}/*/info"  # a query here reaches every robot's info queryable


def robot_keys(robot: str = DEFAULT_ROBOT_ID) -> RobotKeys:
    base = f"{KEY_ROOT}/{check_robot_id(robot)}"
    return RobotKeys(robot, f"{base}/cmd", f"{base}/camera", f"{base}/state", f"{base}/info", f"{base}/link")


class _Message(BaseModel):
    # tendril.link.LinkMessage, the link's messages, is as strict (tests/library/test_link_model.py)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    def to_json(self) -> bytes:
        """Compact JSON; fields that are None appear as null."""
        return self.model_dump_json().encode()


# A command's (run, seq), and every reply that echoes them, stay in these bounds:
# a robot never repeats a value it could not have accepted.
RunId = Annotated[StrictStr, Field(min_length=1, max_length=128)]
Seq = Annotated[StrictInt, Field(ge=0, le=2**63 - 1)]


class Command(_Message):
    """learner -> robot on ``tendril/<robot>/cmd``; (run, seq) names it uniquely."""

    run: RunId
    seq: Seq
    op: Op
    action: StrictInt | None = Field(None, description="0-based action index (step only)")
    state: StrictInt | None = Field(None, description="0-based state index (reset and goto only)")
    draw: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] | None = Field(
        None, description="step only, optional: the step key a simulated robot's motion model draws its outcome "
                          "with (core/motion.py), so a seeded run is reproducible whatever the link does")

    def to_json(self) -> bytes:
        # only the field its op takes: 'action' for step, 'state' for reset and goto
        return self.model_dump_json(exclude_none=True).encode()

    @model_validator(mode="after")
    def _fields_match_op(self) -> Command:
        if self.op == "step":
            if self.action is None or self.state is not None:
                raise ValueError("op 'step' takes 'action' and no 'state'")
        elif self.state is None or self.action is not None:
            raise ValueError(f"op {self.op!r} takes 'state' and no 'action'")
        if self.draw is not None and self.op != "step":
            raise ValueError("only op 'step' takes 'draw'")
        return self


class ReplyMeta(_Message):
    """robot -> learner: the outcome of one command, on ``state`` and as the camera attachment."""

    run: RunId
    seq: Seq
    state: int = Field(description="the robot's state after the command")
    valid: bool
    reason: Reason | None = Field(description="why the command was refused; null when valid")
    stamp: float = Field(description="robot wall time (Unix seconds) when the command was applied")
    # Only with a scenario's motion model on (core/motion.py), on a step that moved or tried to; left
    # out of every dump otherwise, so without a motion model a reply is byte for byte what it was.
    motion: MoveOutcome | None = Field(None, exclude_if=lambda v: v is None,
                                       description="'reached', 'failed' (stayed put) or 'slipped' "
                                                   "(landed on a neighbour of the target)")
    target: int | None = Field(None, exclude_if=lambda v: v is None,
                               description="the state the step commanded; 'state' is the one reached")
    # Optional, so that replies of robots from before it stay valid (a 3-feature run needs none);
    # left out when absent (exclude_if), so such a reply is written as it always was.
    centre_distance: float | None = Field(
        None, ge=0.0, le=1.0, exclude_if=lambda c: c is None,
        description="the goal's distance from the image centre / half-diagonal in this reply's picture, by the "
                    "robot's segmentation (1: no goal seen): the centring feature dC's cue (core/features.py)")

    @model_validator(mode="after")
    def _reason_iff_invalid(self) -> ReplyMeta:
        if self.valid != (self.reason is None):
            raise ValueError("reason must be null exactly when valid is true")
        if (self.motion is None) != (self.target is None):
            raise ValueError("motion and target come together")
        if self.motion is not None and not self.valid:
            raise ValueError("a refused command has no motion outcome")
        return self


class ErrorReply(_Message):
    """robot -> learner on ``state``: a command that could not be read or is out of range."""

    run: RunId | None = Field(None, description="the command's run, if it could be read and is valid")
    seq: Seq | None = Field(None, description="the command's seq, if it could be read and is valid")
    state: int = Field(description="the robot's current state (unchanged)")
    error: str
    code: Literal["invalid", "unsynchronised"] = Field(
        "invalid", description="'unsynchronised': a step from a run that did not reset or goto the robot last; "
                               "send goto (or reset) and step again. 'invalid': the command itself is wrong")
    stamp: float


def parse_state_message(data: bytes) -> ReplyMeta | ErrorReply:
    """Decode a message from ``tendril/<robot>/state`` (or a camera attachment)."""
    obj = json.loads(data)
    return ErrorReply.model_validate(obj) if "error" in obj else ReplyMeta.model_validate(obj)


def parse_link_change(data: bytes) -> LinkChange:
    """Decode a link change sent to ``tendril/<robot>/link`` (a command's size at most); InputError says why not."""
    return parse_bounded(LinkChange, data, MAX_COMMAND_BYTES, "link change")


class RobotInfo(_Message):
    """The answer of the ``tendril/<robot>/info`` queryable."""

    robot: str
    version: str
    scenario: Scenario
    lattice: dict = Field(description="Lattice.describe(): DoFs, state and action names")
    link: LinkSettings
    state: int = Field(description="the robot's current state")
    max_command_bytes: int
    link_stats: dict[Literal["inbound", "outbound"], LinkStats] = Field(
        description="inbound: commands on their way to the robot; outbound: its replies")


# --- the learner's job plane: the gateway hands runs to a learner -------------

LEARNER_JOBS_KEY = f"{KEY_ROOT}/learner/jobs"  # queryable: a TrainJob in, an acknowledgement out
RUN_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$"


def learner_alive_key(learner_id: str) -> str:
    """A learner's own queryable: it answers while it serves (its health check asks here)."""
    return f"{KEY_ROOT}/learner/{check_robot_id(learner_id)}/alive"


ALL_LEARNER_TOKENS = f"{KEY_ROOT}/learner/*"  # a liveliness subscriber here sees every learner come and go


def learner_token_key(learner_id: str) -> str:
    """A learner's liveliness token: it exists exactly while the learner's session does (the gateway's
    view of who is alive; a SIGKILLed learner's token goes when the router drops its session)."""
    return f"{KEY_ROOT}/learner/{check_robot_id(learner_id)}"


def learner_of_token(key: str) -> str | None:
    """The learner id a liveliness token's key names, or None if the key is not one."""
    parts = key.split("/")
    if len(parts) != 3 or parts[:2] != [KEY_ROOT, "learner"] or not ROBOT_ID_PATTERN.fullmatch(parts[2]):
        return None
    return parts[2]


def learner_jobs_key(learner_id: str) -> str:
    """A learner's own job queryable ("*" for all): the gateway sends each run to its one assignee here."""
    learner = learner_id if learner_id == "*" else check_robot_id(learner_id)
    return f"{KEY_ROOT}/learner/{learner}/jobs"


def run_status_key(run_id: str) -> str:
    """Where a learner puts the RunStatus of a run for anyone watching ("*" for all runs)."""
    return f"{KEY_ROOT}/learner/runs/{run_id}/status"


def learner_status_key(learner_id: str, run_id: str) -> str:
    """The same RunStatus under the learner's own id ("*" for all): the one the gateway believes,
    since access control lets only that learner put there."""
    learner = learner_id if learner_id == "*" else check_robot_id(learner_id)
    return f"{KEY_ROOT}/learner/{learner}/runs/{run_id}/status"


def run_cancel_key(run_id: str) -> str:
    """A put here cancels the run ("*" to listen for every run)."""
    return f"{KEY_ROOT}/learner/runs/{run_id}/cancel"


# A job is a few hundred bytes, or a few KB when it carries its scenario: the
# bound of a scenario file. A status is a few hundred bytes with an error text
# of at most MAX_STATUS_ERROR_CHARS characters (4 bytes each at worst).
MAX_JOB_BYTES = 1_000_000
MAX_STATUS_ERROR_CHARS = 4000
MAX_STATUS_BYTES = 32_768
# What one run may ask of a learner, in steps (iterations x executions): 10^7
# steps keep one robot busy for about three hours at 1 ms a step. The learner
# still keeps theta's whole history of such a run (about 1.6 GB as Python lists,
# rewritten in every checkpoint); only the policy file downsamples it.
MAX_RUN_STEPS = 10_000_000
LearnerId = Annotated[str, Field(pattern=ROBOT_ID_PATTERN.pattern,
                                 description="the learner's id (TENDRIL_LEARNER_ID), one chunk of a key expression")]


def check_run_steps(iterations: int, executions: int) -> None:
    """ValueError when a run of ``iterations`` x ``executions`` exceeds MAX_RUN_STEPS."""
    steps = iterations * executions
    if steps > MAX_RUN_STEPS:
        raise ValueError(f"{iterations} iterations x {executions} executions are {steps} steps; "
                         f"a run may take at most {MAX_RUN_STEPS}")


def _builtin_name(name: str) -> str:
    if name not in builtin_scenarios():
        raise ValueError(f"{name!r} is not a built-in scenario ({', '.join(builtin_scenarios())}); a job names a "
                         "built-in or carries the scenario itself, never a file")
    return name


def _scenario_form(value: object) -> str:
    return "builtin" if isinstance(value, str) else "object"


# A string is a built-in's name and an object a whole scenario, each validated
# as that alone (the discriminator), so the learner never reads a path it is sent.
JobScenario = Annotated[
    Annotated[Annotated[str, AfterValidator(_builtin_name)], Tag("builtin")] | Annotated[Scenario, Tag("object")],
    Discriminator(_scenario_form),
]


RobotId = Annotated[str, StringConstraints(pattern=ROBOT_ID_PATTERN.pattern)]


class RunFields(BaseModel):
    """What a run asks of a learner, in every shape of the run: the fields the gateway's POST /runs
    body (tendril.api.schemas.RunRequest) and the TrainJob share, defined here once.

    Each shape adds its own: the REST body names its scenario and warm start as a user does, the
    job carries the scenario and theta0 themselves; the learner's RunConfig is built from the job.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    robots: list[RobotId] = Field(default_factory=list, max_length=64,
                                  description="robot ids; empty: every robot that serves the run's scenario")
    iterations: int = Field(ge=1, le=10_000_000, description="iterations per execution")
    seed: int = Field(0, ge=0, le=2**63 - 1)
    executions: int = Field(1, ge=1, le=10_000, description=f"iterations x executions at most {MAX_RUN_STEPS}")
    link_profile: str | None = Field(
        None, description="a link profile (tendril.link.LINK_PROFILES) the learner sets on each of the run's robots "
                          "before the first step, recorded in the policy's provenance; null: the robots' links stay "
                          "as they are")

    @field_validator("robots")
    @classmethod
    def _distinct(cls, robots: list[str]) -> list[str]:
        if len(set(robots)) != len(robots):
            raise ValueError("robot ids must be distinct")
        return robots

    @field_validator("link_profile")
    @classmethod
    def _known_profile(cls, profile: str | None) -> str | None:
        if profile is not None and profile not in LINK_PROFILES:
            raise ValueError(f"unknown link profile {profile!r}; known: {', '.join(LINK_PROFILES)}")
        return profile

    def run_fields(self) -> dict[str, object]:
        """The values of these shared fields, to build another shape of the same run from."""
        return self.model_dump(include=set(RunFields.model_fields))


class BoundedRun(RunFields):
    """RunFields of at most MAX_RUN_STEPS steps: what a learner takes, and so what the gateway accepts."""

    @model_validator(mode="after")
    def _bounded_work(self) -> BoundedRun:
        check_run_steps(self.iterations, self.executions)
        return self


class TrainJob(_Message, BoundedRun):
    """A training run for a learner (the gateway's POST /runs, on the wire): the run's fields and what the
    learner needs besides, the scenario itself (or a built-in's name) and a warm start's theta."""

    run_id: str = Field(pattern=RUN_ID_PATTERN)
    scenario: JobScenario = Field(description="a built-in scenario's name, or a whole scenario object")
    theta0: tuple[float, float, float] | tuple[float, float, float, float] | None = Field(
        None, description="warm start: the stored policy's theta (one coefficient per learning.features)")
    warm_start_from: str | None = Field(None, description="the id of the policy theta0 came from")
    learner: LearnerId | None = Field(None, description="the one learner the gateway assigned the run to; "
                                                        "any other refuses it. null: whoever takes it (one learner)")


class JobAccepted(_Message):
    """A learner's acknowledgement of a TrainJob: the reply to the query on LEARNER_JOBS_KEY."""

    accepted: str = Field(pattern=RUN_ID_PATTERN, description="the job's run_id")
    learner: LearnerId


class RunStatus(_Message):
    """A learner's report on a run, on ``run_status_key(run_id)``; ``learner`` is who sends it."""

    run_id: str = Field(pattern=RUN_ID_PATTERN)
    learner: LearnerId
    status: Literal["running", "interrupted", "succeeded", "failed", "cancelled"] = Field(
        description="interrupted: the learner stopped with the run under way; it resumes when the learner starts")
    iteration: int = Field(ge=0, description="iterations done, over all executions")
    total: int = Field(ge=0)
    policy_id: int | None = Field(None, ge=1, description="the gateway's id of the stored policy, on success")
    error: str | None = Field(None, max_length=MAX_STATUS_ERROR_CHARS)
    # Optional, so that statuses of learners from before it stay valid; strict, so that a number sent as
    # a string or a bool is refused rather than coerced (NaN and infinities are refused for every message).
    theta: tuple[StrictFloat, StrictFloat, StrictFloat] | tuple[StrictFloat, StrictFloat, StrictFloat, StrictFloat] \
        | None = Field(None, description="mean theta over the run's executions so far (those started), for live "
                                         "plots; 4 components when the scenario's learning.features names dC")


def parse_train_job(data: bytes) -> TrainJob:
    """Decode a job; InputError says what is wrong."""
    return parse_bounded(TrainJob, data, MAX_JOB_BYTES, "training job")


def parse_job_accepted(data: bytes) -> JobAccepted:
    """Decode a learner's acknowledgement; InputError says what is wrong."""
    return parse_bounded(JobAccepted, data, MAX_STATUS_BYTES, "job acknowledgement")


def parse_run_status(data: bytes) -> RunStatus:
    """Decode a run status; InputError says what is wrong."""
    return parse_bounded(RunStatus, data, MAX_STATUS_BYTES, "run status")


Message = TypeVar("Message", bound=BaseModel)  # ours, or the link's (tendril.link)


def parse_bounded(model: type[Message], data: bytes, max_bytes: int, what: str) -> Message:
    """``data`` as a ``model`` message, its size checked before the parser sees it; InputError says why not."""
    if len(data) > max_bytes:
        raise InputError(f"bad {what}: {len(data)} bytes, more than the {max_bytes} allowed")
    try:
        return model.model_validate_json(data)
    except (ValidationError, InputError) as exc:
        detail = describe_briefly(exc) if isinstance(exc, ValidationError) else str(exc)
        raise InputError(f"bad {what}: {detail}") from None
