"""The web page: the policies, one policy, the runs, one run (live), a comparison (HTML rendered here);
and the API's own docs (/docs, /redoc, /openapi.json), which are reads like the rest."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, Response

from tendril.core.lattice import MAX_STATES
from tendril.policy_file import PolicyFile

from tendril.api.auth import require_read
from tendril.api.deps import registry
from tendril.api.figures_theta import standalone_theta_figure
from tendril.api.pages import error_page, not_found_page, policy_list
from tendril.api.pages_compare import compare_page, parse_ids
from tendril.api.pages_policy import policy_page
from tendril.api.pages_runs import RUN_X_LABEL, STATUSES, axis_end, run_list, run_page
from tendril.api.schemas import MAX_ID, RobotId, ScenarioName, TagName
from tendril.api.storage import NotFound, Registry

router = APIRouter(include_in_schema=False, dependencies=[Depends(require_read)], default_response_class=HTMLResponse)
PAGE_SIZE = 200  # rows of a list page: the newest ones
RunIdPath = Annotated[str, Path(max_length=200)]


@router.get("/")
def index(reg: Annotated[Registry, Depends(registry)], scenario: ScenarioName | None = None,
          robot: RobotId | None = None, tag: TagName | None = None) -> HTMLResponse:
    metas = reg.policies.list(scenario, robot, tag, PAGE_SIZE, 0)
    filters = {"scenario": scenario, "robot": robot, "tag": tag}
    return HTMLResponse(policy_list([(m, reg.policies.labels(m.id)) for m in metas], filters))


@router.get("/ui/policies/{policy_id}")
def policy(policy_id: Annotated[int, Path(ge=1, le=MAX_ID)], reg: Annotated[Registry, Depends(registry)],
           slice_index: Annotated[int | None, Query(alias="slice", ge=0, le=MAX_STATES)] = None) -> HTMLResponse:
    try:
        stored = reg.policies.get(policy_id)
    except NotFound:
        return HTMLResponse(not_found_page(f"Policy {policy_id}"), status_code=404)
    parsed = PolicyFile.model_validate_json(stored.body)
    return HTMLResponse(policy_page(stored.meta, reg.policies.labels(policy_id), parsed,
                                    run_known=run_exists(reg, stored.meta.run_id), asked_slice=slice_index))


@router.get("/ui/runs")
def runs(reg: Annotated[Registry, Depends(registry)], status: Annotated[str | None, Query(max_length=40)] = None
         ) -> HTMLResponse:
    if status is not None and status not in STATUSES:
        return HTMLResponse(error_page("Runs", f"{status!r} is not a run status; a run is one of "
                                               f"{', '.join(STATUSES)}."), status_code=400)
    return HTMLResponse(run_list(reg.runs.list(status, None, PAGE_SIZE, 0), status))


@router.get("/ui/runs/{run_id}")
def run(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> HTMLResponse:
    try:
        stored = reg.runs.get(run_id)
        iterations, history = reg.runs.theta_history(run_id)
    except NotFound:
        return HTMLResponse(not_found_page(f"Run {run_id}"), status_code=404)
    return HTMLResponse(run_page(stored, iterations, history))


@router.get("/ui/runs/{run_id}/theta.svg", response_class=Response)
def run_theta_svg(run_id: RunIdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The run page's theta plot alone, which its script fetches while the run trains."""
    stored = reg.runs.get(run_id)  # NotFound: the API's 404
    iterations, history = reg.runs.theta_history(run_id)
    svg = standalone_theta_figure(iterations, history, RUN_X_LABEL, "No theta reported yet.",
                                  last=axis_end(stored, iterations))
    return Response(svg, media_type="image/svg+xml", headers={"Cache-Control": "no-store"})


@router.get("/ui/compare")
def compare(reg: Annotated[Registry, Depends(registry)], ids: Annotated[list[str] | None, Query()] = None
            ) -> HTMLResponse:
    try:
        wanted = parse_ids(ids or [], MAX_ID)
    except ValueError as exc:
        return HTMLResponse(error_page("Compare policies", str(exc)), status_code=400)
    found, missing = [], []  # at most MAX_COMPARE of each
    for policy_id in wanted:
        try:
            found.append(reg.policies.get(policy_id))
        except NotFound:
            missing.append(str(policy_id))
    if missing:
        return HTMLResponse(not_found_page(f"Policy {missing[0]}"), status_code=404)
    return HTMLResponse(compare_page([s.meta for s in found], [PolicyFile.model_validate_json(s.body) for s in found]))


def run_exists(reg: Registry, run_id: str) -> bool:
    """Whether a policy's provenance names a run of this gateway (a policy trained elsewhere names none)."""
    try:
        reg.runs.get(run_id)
    except NotFound:
        return False
    return True


# FastAPI's own docs routes would be open to anyone; these take the read token when reads do.
@router.get("/openapi.json", response_class=JSONResponse)
def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs")
def swagger(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{request.app.title} - Swagger UI")


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    return get_redoc_html(openapi_url="/openapi.json", title=f"{request.app.title} - ReDoc")
