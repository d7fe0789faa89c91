"""Every error the API returns has one shape: {"detail": "...", "errors": ["field: problem", ...]}."""

from __future__ import annotations

import email.message
import json
from typing import TypeVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException

from tendril.errors import describe_problems

from .schemas import Error
from .storage import Conflict, NotFound

ERROR_RESPONSES = {status: {"model": Error, "description": what} for status, what in {
    400: "a Content-Length that is not a number; a body that cannot be parsed",
    401: "no bearer token",
    403: "wrong bearer token",
    404: "no such policy, alias or run",
    409: "contradicts what is stored (a reserved alias, another scenario's policy, a finished run)",
    408: "the body took longer than TENDRIL_API_BODY_TIMEOUT_S to arrive",
    413: "body over TENDRIL_API_MAX_BODY_BYTES",
    415: "the body is not declared as JSON",
    422: "invalid request; `errors` lists each problem",
    503: "writes (or reads) are disabled: no TENDRIL_API_TOKEN set; no learner attached; "
         "TENDRIL_API_MAX_UPLOADS uploads under way (see Retry-After)",
}.items()}
Model = TypeVar("Model", bound=BaseModel)
MAX_LISTED_ERRORS = 50


def error(status: int, detail: str, errors: list[str] | None = None, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail, "errors": errors or []}, status_code=status, headers=headers)


def is_json(content_type: str) -> bool:
    """application/json or application/*+json, as FastAPI decides whether to parse a body."""
    message = email.message.Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (subtype == "json" or subtype.endswith("+json"))


def body_as(model: type[Model], body: bytes, content_type: str | None) -> Model:
    """The body validated as ``model``, failing exactly as FastAPI fails for a body parameter
    (the handlers below then answer 415, 422 or 400).

    A plain function, so that a big body can be parsed in a worker thread: FastAPI parses body
    parameters in the event loop, where an 8 MB policy would stall every other request.
    """
    if not body:
        raise RequestValidationError([{"type": "missing", "loc": ("body",), "msg": "Field required", "input": None}])
    if not is_json(content_type or ""):  # the handler below answers 415, as for FastAPI's strict content type
        raise RequestValidationError([{"type": "model_type", "loc": ("body",), "msg": "not JSON", "input": None}])
    try:  # pydantic's own parser takes half the time of json.loads and model_validate ...
        return model.model_validate_json(body)
    except ValidationError:
        pass  # ... but its errors read otherwise: parse again as FastAPI does, which decides
    try:
        data = json.loads(body)
    except json.JSONDecodeError as exc:
        raise RequestValidationError([{"type": "json_invalid", "loc": ("body", exc.pos), "msg": "JSON decode error",
                                       "input": {}, "ctx": {"error": exc.msg}}]) from None
    except (ValueError, RecursionError):  # not UTF-8, or nested deeper than the parser goes
        raise HTTPException(400, "there was an error parsing the body: it is not UTF-8 or nested too deeply") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]) from None


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        content_type = request.headers.get("content-type", "")
        body_errors = any(e.get("loc", ())[:1] == ("body",) for e in exc.errors())
        if body_errors and not is_json(content_type):
            # FastAPI leaves a body that is not declared JSON unparsed; say so instead of "not an object"
            return error(415, f"send the body as JSON with 'Content-Type: application/json' (got {content_type!r})")
        found = exc.errors()
        # a hostile body can hold a million wrong values: name the first few, count the rest
        problems = describe_problems(found, MAX_LISTED_ERRORS, default_where="request")
        return error(422, "the request is invalid: " + "; ".join(problems[:3]) + (" ..." if len(found) > 3 else ""),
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
