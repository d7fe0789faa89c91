"""Policy versions: upload, list, read, download, their table and theta, tags."""

from __future__ import annotations

import json
from typing import Annotated
from urllib.parse import quote

import anyio
from fastapi import APIRouter, Depends, Path, Query, Request, Response, status

from tendril.policy_file import ActionTable, PolicyFile, history_iterations

from tendril.api.auth import require_read, require_upload, require_write
from tendril.api.deps import policy_labels, registry, stored_policy
from tendril.api.errors import ERROR_RESPONSES, body_as
from tendril.api.schemas import (
    MAX_ID,
    PolicyCreated,
    PolicyDetail,
    PolicyList,
    PolicySummary,
    RobotId,
    ScenarioName,
    TagName,
    Tags,
    TagsRequest,
    ThetaHistory,
)
from tendril.api.storage import PolicyMeta, Registry
from tendril.api.views import detail_bytes, download_filename, summary

router = APIRouter(tags=["policies"], responses=ERROR_RESPONSES)
IdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="the policy's numeric id")]
THETA_COMPONENTS = ["dI_avg", "dS_obj", "B"]
CENTRING_COMPONENT = "dC"  # a fourth coefficient: the policy learnt the centring feature (core/features.py)


def theta_components(n: int) -> list[str]:
    """What each of a theta's ``n`` coefficients weighs: the paper's three, then dC if there is a fourth."""
    return THETA_COMPONENTS + [CENTRING_COMPONENT] * (n - len(THETA_COMPONENTS))
UPLOAD_PATH = "/policies"  # POST: the uploads app.py's RequestGate bounds in number
# The upload reads its body itself (see upload_policy), so its schema is declared here; PolicyFile
# is in the components because GET .../download answers with it.
POLICY_BODY = {"required": True, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/PolicyFile"}}}}
# RFC 5987 attr-char beyond what urllib.parse.quote always keeps (letters, digits, "_.-~")
ATTR_CHARS = "!#$&+^`|"


@router.get("/policies", response_model=PolicyList, dependencies=[Depends(require_read)])
def list_policies(reg: Annotated[Registry, Depends(registry)], scenario: ScenarioName | None = None,
                  robot: RobotId | None = None, tag: TagName | None = None,
                  limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                  offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> PolicyList:
    """Newest first. `robot` matches policies trained on that robot (alone or with others)."""
    metas = reg.policies.list(scenario, robot, tag, limit, offset)
    return PolicyList(policies=[PolicySummary(**summary(m, reg.policies.labels(m.id))) for m in metas])


@router.post(UPLOAD_PATH, response_model=PolicyCreated, status_code=status.HTTP_201_CREATED,
             dependencies=[Depends(require_upload)], openapi_extra={"requestBody": POLICY_BODY},
             responses={200: {"model": PolicyCreated, "description": "an identical policy was stored already"}})
async def upload_policy(request: Request, response: Response,
                        reg: Annotated[Registry, Depends(registry)]) -> PolicyCreated:
    """Store a new immutable version. Re-uploading the same policy returns the stored version (200)."""
    body, content_type = await request.body(), request.headers.get("content-type")

    def store() -> tuple[PolicyMeta, bool]:  # the policy only: no run is linked by an upload
        return reg.policies.add(body_as(PolicyFile, body, content_type))

    # Parsing and storing a body of megabytes takes long enough to stall the event loop, so it
    # runs in a worker thread; and in one only (app.state.upload_limiter): it holds the GIL in long
    # C calls, and several such threads at once would keep the loop, and /health, waiting in turn.
    meta, created = await anyio.to_thread.run_sync(store, limiter=request.app.state.upload_limiter)
    if not created:
        response.status_code = status.HTTP_200_OK
    response.headers["Location"] = f"/policies/{meta.id}"
    return PolicyCreated(id=meta.id, version=meta.version, checksum=meta.checksum, created=created)


@router.get("/policies/{policy_id}", response_model=PolicyDetail, dependencies=[Depends(require_read)])
async def get_policy(policy_id: IdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The version's metadata, tags, aliases and the policy (provenance in `policy.provenance`)."""
    return await detail_response(reg, policy_id)


@router.get("/policies/{policy_id}/download", response_model=PolicyFile, dependencies=[Depends(require_read)])
async def download_policy(policy_id: IdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The policy file exactly as stored: its sha256 is the version's checksum."""
    stored = await stored_policy(reg.policies, policy_id)
    return Response(stored.body, media_type="application/json", headers={
        "ETag": f'"{stored.meta.checksum}"',
        "Content-Disposition": content_disposition(download_filename(stored.meta))})


def content_disposition(filename: str) -> str:
    """An attachment header per RFC 6266: an ASCII ``filename`` for old clients, with anything but
    letters, digits and ``._+-`` as ``_``, and the exact name as ``filename*`` (RFC 5987, UTF-8)."""
    fallback = "".join(c if c.isascii() and (c.isalnum() or c in "._+-") else "_" for c in filename)
    return f"attachment; filename=\"{fallback}\"; filename*=UTF-8''{quote(filename, safe=ATTR_CHARS)}"


@router.get("/policies/{policy_id}/table", response_model=ActionTable, dependencies=[Depends(require_read)])
async def policy_table(policy_id: IdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """Table I's form: percent[action][state], the mean of the executions' final policies."""
    stored = await stored_policy(reg.policies, policy_id)
    return Response(json.dumps(json.loads(stored.body)["table"]), media_type="application/json")


@router.get("/policies/{policy_id}/theta", response_model=ThetaHistory, dependencies=[Depends(require_read)])
async def policy_theta(policy_id: IdPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The final theta and the mean theta against iteration (empty when the learner kept none)."""
    body = json.loads((await stored_policy(reg.policies, policy_id)).body)
    iterations = history_iterations(len(body["theta_history"]), body["provenance"]["iterations"])
    theta = {"components": theta_components(len(body["theta"])), "theta": body["theta"],
             "theta_history": body["theta_history"],
             "iterations": iterations}
    return Response(json.dumps(theta), media_type="application/json")


@router.post("/policies/{policy_id}/tags", response_model=Tags, dependencies=[Depends(require_write)])
def add_tags(policy_id: IdPath, request: TagsRequest, reg: Annotated[Registry, Depends(registry)]) -> Tags:
    """Add free tags (existing ones are kept); returns all of the policy's tags."""
    return Tags(tags=reg.policies.add_tags(policy_id, request.tags))


@router.delete("/policies/{policy_id}/tags/{tag}", response_model=Tags, dependencies=[Depends(require_write)])
def remove_tag(policy_id: IdPath, tag: TagName, reg: Annotated[Registry, Depends(registry)]) -> Tags:
    return Tags(tags=reg.policies.remove_tag(policy_id, tag))


async def detail_response(reg: Registry, policy_id: int) -> Response:
    stored = await stored_policy(reg.policies, policy_id)
    labels = await policy_labels(reg.policies, policy_id)
    return Response(detail_bytes(stored, labels), media_type="application/json")

