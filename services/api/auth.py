"""Bearer-token checks: every write needs TENDRIL_API_TOKEN; reads only when configured so.

TENDRIL_API_UPLOAD_TOKEN, when set, is a second token that may upload policies and nothing else:
learners hold it, so a stolen learner cannot start, cancel or re-point runs and aliases.

A write is any request but GET, HEAD and OPTIONS: limits.RequestGate checks its header before the
body is read, and the routers' require_write checks again (and documents it in OpenAPI)."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.security.utils import get_authorization_scheme_param

from .settings import ApiSettings

bearer = HTTPBearer(auto_error=False, description="the gateway's TENDRIL_API_TOKEN")


def _check_token(settings: ApiSettings, credentials: HTTPAuthorizationCredentials | None, what: str,
                 upload: bool = False) -> None:
    token, upload_token = settings.api_token, settings.api_upload_token
    if token is None and (upload_token is None or not upload):
        if settings.api_insecure:
            return
        # A server that was given no token refuses rather than accepting anyone:
        # an operator who forgot the token finds out at the first write, not after an intrusion.
        raise HTTPException(503, f"{what} are disabled: the gateway has no TENDRIL_API_TOKEN "
                                 "(set one, or TENDRIL_API_INSECURE=true for local use only)")
    if credentials is None:
        raise HTTPException(401, f"{what} need the header 'Authorization: Bearer <token>'",
                            headers={"WWW-Authenticate": "Bearer"})
    given = credentials.credentials.encode()
    if token is not None and hmac.compare_digest(given, token.get_secret_value().encode()):
        return
    if upload_token is not None and hmac.compare_digest(given, upload_token.get_secret_value().encode()):
        if upload:
            return
        raise HTTPException(403, "this is the upload token: it may only upload policies (POST /policies)")
    raise HTTPException(403, "the bearer token is wrong")


Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


async def require_write(request: Request, credentials: Credentials) -> None:
    _check_token(request.app.state.settings, credentials, "writes")


async def require_upload(request: Request, credentials: Credentials) -> None:
    """A write that the upload token may make as well as the full one: POST /policies."""
    _check_token(request.app.state.settings, credentials, "uploads", upload=True)


async def require_read(request: Request, credentials: Credentials) -> None:
    settings: ApiSettings = request.app.state.settings
    if settings.api_read_token_required:
        _check_token(settings, credentials, "reads")


def check_write_header(settings: ApiSettings, authorization: str | None, upload: bool = False) -> None:
    """require_write from the raw Authorization header, for the middleware that runs before
    FastAPI: the header is read as HTTPBearer reads it, so both give the same answer."""
    scheme, token = get_authorization_scheme_param(authorization)
    bearer_given = bool(authorization) and scheme.lower() == "bearer" and bool(token)
    credentials = HTTPAuthorizationCredentials(scheme=scheme, credentials=token) if bearer_given else None
    _check_token(settings, credentials, "uploads" if upload else "writes", upload)
