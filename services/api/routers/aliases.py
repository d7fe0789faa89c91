"""Aliases: movable names of a scenario's policies ("latest", "production", ...), and deployments by alias."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Response, status
from starlette.concurrency import run_in_threadpool

from tendril.policy_file import PolicyFile

from tendril.api.auth import require_read, require_write
from tendril.api.deps import registry, stored_policy
from tendril.api.errors import ERROR_RESPONSES
from tendril.api.schemas import (
    Alias,
    AliasList,
    AliasName,
    AliasRequest,
    PolicyDetail,
    ScenarioName,
)
from tendril.api.storage import Registry
from .policies import detail_response

router = APIRouter(tags=["aliases"], responses=ERROR_RESPONSES)
ScenarioPath = Annotated[ScenarioName, Path(description="the scenario's name (scenario.name in the policy)")]
AliasPath = Annotated[AliasName, Path(description="'latest' (the newest version) or a name set with PUT /aliases")]


@router.get("/scenarios/{scenario}/aliases", response_model=AliasList, dependencies=[Depends(require_read)])
def list_aliases(scenario: ScenarioPath, reg: Annotated[Registry, Depends(registry)]) -> AliasList:
    found = reg.aliases.aliases(scenario)
    return AliasList(aliases=[Alias(scenario=scenario, alias=alias, policy_id=pid) for alias, pid in found])


@router.get("/scenarios/{scenario}/policies/{alias}", response_model=PolicyDetail, dependencies=[Depends(require_read)])
async def get_policy_by_alias(scenario: ScenarioPath, alias: AliasPath,
                              reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The same body as GET /policies/{id} for the policy the alias points to now."""
    policy_id = await run_in_threadpool(reg.aliases.resolve, scenario, alias)
    return await detail_response(reg, policy_id)


@router.get("/deployments/{scenario}/{alias}", response_model=PolicyFile, dependencies=[Depends(require_read)])
async def deployment(scenario: ScenarioPath, alias: AliasPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    """The policy file a robot of this scenario should run, as stored; X-Policy-Id says which version it is."""
    policy_id = await run_in_threadpool(reg.aliases.resolve, scenario, alias)
    stored = await stored_policy(reg.policies, policy_id)
    return Response(stored.body, media_type="application/json", headers={
        "ETag": f'"{stored.meta.checksum}"', "X-Policy-Id": str(policy_id),
        "X-Policy-Version": str(stored.meta.version)})


@router.put("/aliases/{scenario}/{alias}", response_model=Alias, dependencies=[Depends(require_write)])
def set_alias(scenario: ScenarioPath, alias: AliasPath, request: AliasRequest,
              reg: Annotated[Registry, Depends(registry)]) -> Alias:
    """Point the alias at a policy of the same scenario (created or moved)."""
    reg.aliases.set_alias(scenario, alias, request.policy_id)
    return Alias(scenario=scenario, alias=alias, policy_id=request.policy_id)


@router.delete("/aliases/{scenario}/{alias}", status_code=status.HTTP_204_NO_CONTENT,
               dependencies=[Depends(require_write)])
def delete_alias(scenario: ScenarioPath, alias: AliasPath, reg: Annotated[Registry, Depends(registry)]) -> Response:
    reg.aliases.delete_alias(scenario, alias)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
