"""Training runs handed to a learner through the RunDispatcher."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Path, Query, status

from tendril.api.auth import require_read, require_write
from tendril.api.deps import dispatcher, optional_dispatcher, registry
from tendril.api.dispatch import RunDispatcher
from tendril.api.errors import ERROR_RESPONSES
from tendril.api.schemas import Run, RunList, RunRequest, RunStatus, RunTheta, ScenarioName
from tendril.api.storage import NotFound, Registry
from tendril.api.views import run_view
from .policies import THETA_COMPONENTS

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
        reg.runs.finish(run.id, None, f"the run was not handed to a learner: {exc}")
    return run_view(reg.runs.get(run.id))


@router.get("/runs", response_model=RunList, dependencies=[Depends(require_read)])
def list_runs(reg: Annotated[Registry, Depends(registry)], status: RunStatus | None = None,
              scenario: ScenarioName | None = None, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> RunList:
    """Newest first."""
    return RunList(runs=[run_view(r) for r in reg.runs.list(status, scenario, limit, offset)])


@router.get("/runs/{run_id}", response_model=Run, dependencies=[Depends(require_read)])
def get_run(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> Run:
    return run_view(reg.runs.get(run_id))


@router.get("/runs/{run_id}/theta", response_model=RunTheta, dependencies=[Depends(require_read)])
def get_run_theta(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> RunTheta:
    """The mean theta its learner reported as the run trained (empty before the first report, and for
    runs of learners that report none); the run's policy keeps the full history once it is done."""
    iterations, history = reg.runs.theta_history(run_id)
    return RunTheta(components=THETA_COMPONENTS, theta=history[-1] if history else None, theta_history=history,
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
    return run_view(run)


def warm_start_id(reg: Registry, request: RunRequest) -> int | None:
    if request.warm_start is None:
        return None
    try:
        if isinstance(request.warm_start, int):
            return reg.policies.get(request.warm_start).meta.id
        return reg.aliases.resolve(request.scenario, request.warm_start)
    except NotFound as exc:
        raise HTTPException(422, f"warm_start: {exc}") from None
