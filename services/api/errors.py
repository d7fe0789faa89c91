"""Every error the API returns has one shape: {"detail": "...", "errors": ["field: problem", ...]}."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from .schemas import Error
from .storage import Conflict, NotFound

ERROR_RESPONSES = {status: {"model": Error, "description": what} for status, what in {
    401: "no bearer token",
    403: "wrong bearer token",
    404: "no such policy, alias or run",
    409: "contradicts what is stored (a reserved alias, another scenario's policy, a finished run)",
    413: "body over TENDRIL_API_MAX_BODY_BYTES",
    415: "the body is not declared as JSON",
    422: "invalid request; `errors` lists each problem",
    503: "writes (or reads) are disabled: no TENDRIL_API_TOKEN set; or no learner attached",
}.items()}


def error(status: int, detail: str, errors: list[str] | None = None, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail, "errors": errors or []}, status_code=status, headers=headers)


def describe(err: dict) -> str:
    where = ".".join(str(part) for part in err.get("loc", ())) or "request"
    reason = err.get("ctx", {}).get("error") if err.get("type") == "json_invalid" else None
    return f"{where}: {err.get('msg', 'invalid')}" + (f" ({reason})" if reason else "")


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        content_type = request.headers.get("content-type", "")
        body_errors = any(e.get("loc", ())[:1] == ("body",) for e in exc.errors())
        if body_errors and "json" not in content_type:
            # FastAPI leaves a body that is not declared JSON unparsed; say so instead of "not an object"
            return error(415, f"send the body as JSON with 'Content-Type: application/json' (got {content_type!r})")
        problems = [describe(e) for e in exc.errors()]
        return error(422, "the request is invalid: " + "; ".join(problems[:3]) + (" ..." if len(problems) > 3 else ""),
                     problems)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, exc: HTTPException) -> JSONResponse:
        return error(exc.status_code, str(exc.detail), headers=exc.headers)

    @app.exception_handler(NotFound)
    async def not_found(request: Request, exc: NotFound) -> JSONResponse:
        return error(404, str(exc))

    @app.exception_handler(Conflict)
    async def conflict(request: Request, exc: Conflict) -> JSONResponse:
        return error(409, str(exc))
