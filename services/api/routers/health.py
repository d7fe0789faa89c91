"""Liveness: always open, so that probes need no token."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from tendril import __version__

from tendril.api.deps import registry, settings
from tendril.api.schemas import Health
from tendril.api.settings import ApiSettings
from tendril.api.storage import Registry

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(reg: Annotated[Registry, Depends(registry)], config: Annotated[ApiSettings, Depends(settings)]) -> Health:
    writes = "token" if config.api_token is not None else "insecure" if config.api_insecure else "disabled"
    return Health(status="ok", version=__version__, policies=reg.policies.count(), writes=writes)
