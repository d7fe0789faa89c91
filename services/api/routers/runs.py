"""Training runs handed to a learner through the RunDispatcher."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Depends, Header, HTTPException, Path, Query, Request, Response, status
from starlette.concurrency import run_in_threadpool

from tendril.errors import InputError
from tendril.run_checkpoint import LEARNER_HEADER, MAX_CHECKPOINT_BYTES, RunCheckpoint
from tendril.wire import ROBOT_ID_PATTERN

from tendril.api.auth import require_read, require_upload, require_write
from tendril.api.deps import dispatcher, optional_dispatcher, registry
from tendril.api.dispatch import RunDispatcher
from tendril.api.errors import ERROR_RESPONSES, body_as
from tendril.api.schemas import CheckpointStored, Run, RunList, RunRequest, RunStatus, RunTheta, ScenarioName
from tendril.api.storage import NotFound, Registry, StoredRun
from tendril.api.views import run_view
from .policies import theta_components

router = APIRouter(tags=["runs"], responses=ERROR_RESPONSES)
log = logging.getLogger("tendril.api")
RunIdPath = Annotated[str, Path(max_length=200, description="the id POST /runs returned")]


@router.post("/runs", response_model=Run, status_code=status.HTTP_201_CREATED, dependencies=[Depends(require_write)])
def start_run(request: RunRequest, reg: Annotated[Registry, Depends(registry)],
              learner: Annotated[RunDispatcher, Depends(dispatcher)]) -> Run:
    """Queue a run and hand it to the learner. A warm_start alias is resolved now, so the run
    records the exact policy it started from even if the alias moves later. A run that cannot be
    handed out (no learner takes it, a robot does not take its link_profile) is created all the same,
    already failed, with the reason as its error."""
    resolved = request.model_copy(update={"warm_start": warm_start_id(reg, request)})
    run = reg.runs.create(resolved)
    try:
        learner.submit(resolved, run.id)
    except Exception as exc:  # whatever the dispatcher raised: the run must not stay queued forever
        reason = f"the run was not handed to a learner: {exc}"
        if reg.runs.requeue(run.id, None, reason):  # unless another gateway has given it to a learner meanwhile
            reg.runs.finish(run.id, None, reason)
    return run_body(reg.runs.get(run.id))


@router.get("/runs", response_model=RunList, dependencies=[Depends(require_read)])
def list_runs(reg: Annotated[Registry, Depends(registry)], status: RunStatus | None = None,
              scenario: ScenarioName | None = None, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> RunList:
    """Newest first."""
    return RunList(runs=[run_body(r) for r in reg.runs.list(status, scenario, limit, offset)])


@router.get("/runs/{run_id}", response_model=Run, dependencies=[Depends(require_read)])
def get_run(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> Run:
    return run_body(reg.runs.get(run_id))


@router.get("/runs/{run_id}/theta", response_model=RunTheta, dependencies=[Depends(require_read)])
def get_run_theta(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> RunTheta:
    """The mean theta its learner reported as the run trained (empty before the first report, and for
    runs of learners that report none); the run's policy keeps the full history once it is done."""
    iterations, history = reg.runs.theta_history(run_id)
    return RunTheta(components=theta_components(len(history[-1]) if history else 3),
                    theta=history[-1] if history else None, theta_history=history,
                    iterations=iterations)


@router.post("/runs/{run_id}/cancel", response_model=Run, dependencies=[Depends(require_write)])
def cancel_run(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)],
               learner: Annotated[RunDispatcher | None, Depends(optional_dispatcher)]) -> Run:
    """Mark a queued or running run cancelled (409 once it has finished) and tell the learner to stop."""
    run = reg.runs.cancel(run_id)
    if learner is not None:  # without one nothing is running here to stop; the mark is what counts
        try:
            learner.cancel(run_id)
        except Exception:  # the cancel is recorded; a learner that missed it finds its reports refused
            log.exception("the learner could not be told to cancel run %s", run_id)
    return run_body(run)


@router.put("/runs/{run_id}/checkpoint", response_model=CheckpointStored, dependencies=[Depends(require_upload)],
            openapi_extra={"requestBody": {"required": True, "content": {"application/json": {}}}})
async def put_checkpoint(run_id: RunIdPath, request: Request, reg: Annotated[Registry, Depends(registry)],
                         learner: Annotated[str, Header(alias=LEARNER_HEADER, pattern=ROBOT_ID_PATTERN.pattern,
                                                        description="the learner sending it")]) -> CheckpointStored:
    """Keep the run's newest checkpoint (the write or upload token). It counts only from the run's assignee,
    the learner named in the header, checked with the size before the body is parsed: 409 otherwise, and
    413 beyond MAX_CHECKPOINT_BYTES. An older one than kept is answered with ``stored: false``."""
    declared = request.headers.get("content-length")
    if declared is None or not declared.isdigit():
        raise HTTPException(411, "a checkpoint needs a Content-Length header")
    if int(declared) > MAX_CHECKPOINT_BYTES:
        raise HTTPException(413, f"a checkpoint may be at most {MAX_CHECKPOINT_BYTES} bytes, not {declared}")
    body = await request.body()  # the RequestGate has read it, within api_max_body_bytes
    if len(body) > MAX_CHECKPOINT_BYTES:
        raise HTTPException(413, f"a checkpoint may be at most {MAX_CHECKPOINT_BYTES} bytes")
    run = await run_in_threadpool(reg.runs.get, run_id)
    if run.learner != learner:
        raise HTTPException(409, f"run {run_id} is assigned to {run.learner or 'no learner'}, not to {learner}")
    checkpoint = await run_in_threadpool(body_as, RunCheckpoint, body, request.headers.get("content-type"))
    if (checkpoint.run_id, checkpoint.learner) != (run_id, learner):
        raise HTTPException(422, f"the checkpoint is of run {checkpoint.run_id} by {checkpoint.learner}, "
                                 f"not of run {run_id} by {learner}")
    try:
        stored = await run_in_threadpool(reg.checkpoints.put, run_id, checkpoint.seq, body)
    except InputError as exc:  # the store's own bounds: the request is wrong, retrying cannot help
        raise HTTPException(422, str(exc)) from None
    if stored:
        return CheckpointStored(run_id=run_id, seq=checkpoint.seq, stored=True)
    found = await run_in_threadpool(reg.checkpoints.get, run_id)
    if found is None:  # the run ended between the put and this read: its checkpoint went with it
        raise HTTPException(409, f"run {run_id} has ended: its checkpoints are gone")
    return CheckpointStored(run_id=run_id, seq=found.seq, stored=False)


@router.get("/runs/{run_id}/checkpoint", dependencies=[Depends(require_read)],
            responses={200: {"content": {"application/json": {}}, "description": "the newest checkpoint's JSON"}})
def get_checkpoint(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The run's newest checkpoint as its learner sent it (404 when it has none: not started, or ended)."""
    reg.runs.get(run_id)
    found = reg.checkpoints.get(run_id)
    if found is None:
        raise NotFound(f"run {run_id} has no checkpoint")
    return Response(found.body, media_type="application/json", headers={"X-Tendril-Checkpoint-Seq": str(found.seq)})


def run_body(run: StoredRun) -> Run:
    """A run's response body: run_view's, with the learner it is assigned to and why it waits, if it does."""
    return run_view(run).model_copy(update={"learner": run.learner, "queued_reason": run.queued_reason})


def warm_start_id(reg: Registry, request: RunRequest) -> int | None:
    if request.warm_start is None:
        return None
    try:
        if isinstance(request.warm_start, int):
            return reg.policies.get(request.warm_start).meta.id
        return reg.aliases.resolve(request.scenario, request.warm_start)
    except NotFound as exc:
        raise HTTPException(422, f"warm_start: {exc}") from None
