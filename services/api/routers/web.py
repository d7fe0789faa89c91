"""The web page: the policies, and one policy's state graph and theta plot (HTML rendered here);
and the API's own docs (/docs, /redoc, /openapi.json), which are reads like the rest."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from tendril.policy_file import PolicyFile

from tendril.api.auth import require_read
from tendril.api.deps import registry
from tendril.api.pages import not_found_page, policy_list, policy_page
from tendril.api.schemas import MAX_ID, RobotId, ScenarioName, TagName
from tendril.api.storage import NotFound, Registry

router = APIRouter(include_in_schema=False, dependencies=[Depends(require_read)], default_response_class=HTMLResponse)
PAGE_SIZE = 200


@router.get("/")
def index(reg: Annotated[Registry, Depends(registry)], scenario: ScenarioName | None = None,
          robot: RobotId | None = None, tag: TagName | None = None) -> HTMLResponse:
    metas = reg.policies.list(scenario, robot, tag, PAGE_SIZE, 0)
    filters = {"scenario": scenario, "robot": robot, "tag": tag}
    return HTMLResponse(policy_list([(m, reg.policies.labels(m.id)) for m in metas], filters))


@router.get("/ui/policies/{policy_id}")
def policy(policy_id: Annotated[int, Path(ge=1, le=MAX_ID)],
           reg: Annotated[Registry, Depends(registry)]) -> HTMLResponse:
    try:
        stored = reg.policies.get(policy_id)
    except NotFound:
        return HTMLResponse(not_found_page(f"Policy {policy_id}"), status_code=404)
    parsed = PolicyFile.model_validate_json(stored.body)
    return HTMLResponse(policy_page(stored.meta, reg.policies.labels(policy_id), parsed))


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
