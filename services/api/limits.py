"""What the gateway checks before it reads a request body: who sends it, how big it is, how fast
it comes, and how many uploads are under way. Every refusal is decided from the headers (or the
bytes received so far) and closes the connection, so an unread body is never waited for."""

from __future__ import annotations

import re

import anyio
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .auth import check_write_header
from .errors import error
from .settings import ApiSettings

BODYLESS_METHODS = ("GET", "HEAD", "OPTIONS")
# Writes a learner makes besides uploads, which its upload token may make too: its run's checkpoint.
LEARNER_WRITES = (("PUT", re.compile(r"^/runs/[^/]+/checkpoint$")),)
RETRY_AFTER_S = 1  # an upload takes well under a second to handle: by then a slot is likely free


class Refused(Exception):
    """A request answered by the gate itself, before its body reaches a handler."""

    def __init__(self, status: int, detail: str, headers: dict[str, str] | None = None):
        super().__init__(detail)
        self.status, self.detail, self.headers = status, detail, headers or {}

    async def answer(self, scope: Scope, receive: Receive, send: Send) -> None:
        # the rest of the body may still be on its way: closing is cheaper than reading it
        await error(self.status, self.detail, headers={**self.headers, "Connection": "close"})(scope, receive, send)


class RequestGate:
    """ASGI middleware in front of every request that may carry a body: every method but GET,
    HEAD and OPTIONS is a write (auth.py), whatever its path. In this order:

    1. a write without the right token gets 401, 403 or 503 from its headers alone, so nobody
       without the token can make the gateway receive, buffer or parse a byte;
    2. a Content-Length that is not a number gets 400, one over api_max_body_bytes 413;
    3. an upload (a method and path of ``uploads``, or a learner's checkpoint PUT) beyond api_max_uploads
       in flight gets 503 with Retry-After: no queue, since a queue of bodies is unbounded memory;
    4. the body is read in full within api_body_timeout_s (else 408) and up to api_max_body_bytes
       (else 413), then handed on, so a handler never sees half a body nor a limit error.
    """

    def __init__(self, app: ASGIApp, settings: ApiSettings, uploads: frozenset[tuple[str, str]]):
        self.app, self.settings, self.uploads = app, settings, uploads
        self.uploading = 0  # only the event loop's thread touches it: no lock needed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in BODYLESS_METHODS:
            await self.app(scope, receive, send)
            return
        path = scope["path"].removeprefix(scope.get("root_path", ""))
        # a learner's checkpoint PUT is a body of up to MAX_CHECKPOINT_BYTES too: it takes an upload slot
        upload = (scope["method"], path) in self.uploads or learner_write(scope["method"], path)
        try:
            self._check_headers(scope, upload)
            if upload and self.uploading >= self.settings.api_max_uploads:
                raise Refused(503, f"{self.uploading} uploads are being handled, the most this gateway takes at once "
                                   "(TENDRIL_API_MAX_UPLOADS): try again shortly",
                              {"Retry-After": str(RETRY_AFTER_S)})
        except Refused as refusal:
            await refusal.answer(scope, receive, send)
            return
        self.uploading += upload
        try:
            try:
                body = await self._read(receive)
            except Refused as refusal:
                await refusal.answer(scope, receive, send)
                return
            if body is not None:
                await self.app(scope, replay(body, receive), send)
        finally:
            self.uploading -= upload

    def _check_headers(self, scope: Scope, upload: bool) -> None:
        headers = dict(scope["headers"])
        authorization = headers.get(b"authorization")
        try:
            check_write_header(self.settings, None if authorization is None else authorization.decode("latin-1"),
                               upload)
        except HTTPException as exc:
            raise Refused(exc.status_code, str(exc.detail), exc.headers) from None
        declared = headers.get(b"content-length")
        if declared is not None and not declared.isdigit():
            raise Refused(400, "the Content-Length header is not a number")
        if declared is not None and int(declared) > self.settings.api_max_body_bytes:
            raise self._too_big()

    async def _read(self, receive: Receive) -> bytes | None:
        """The whole body, or None when the client went away before sending it."""
        chunks, size = [], 0
        with anyio.move_on_after(self.settings.api_body_timeout_s):
            while True:
                message = await receive()
                if message["type"] == "http.disconnect":
                    return None  # nobody left to answer
                chunk = message.get("body", b"")
                size += len(chunk)
                if size > self.settings.api_max_body_bytes:
                    raise self._too_big()
                chunks.append(chunk)
                if not message.get("more_body", False):
                    return b"".join(chunks)
        # a client that trickles its body would otherwise hold a connection and a buffer for ever
        raise Refused(408, f"the request body did not arrive within {self.settings.api_body_timeout_s:g} s "
                           "(TENDRIL_API_BODY_TIMEOUT_S)")

    def _too_big(self) -> Refused:
        return Refused(413, f"the request body is over the limit of {self.settings.api_max_body_bytes} bytes "
                            "(TENDRIL_API_MAX_BODY_BYTES)")


def learner_write(method: str, path: str) -> bool:
    """Whether METHOD PATH is one of LEARNER_WRITES, which the upload token may make (auth.require_upload)."""
    return any(method == m and pattern.fullmatch(path) for m, pattern in LEARNER_WRITES)


def replay(body: bytes, receive: Receive) -> Receive:
    """A receive that gives the body read already, then whatever the client sends next (its disconnect)."""
    replayed = False

    async def again() -> Message:
        nonlocal replayed
        if replayed:
            return await receive()
        replayed = True
        return {"type": "http.request", "body": body, "more_body": False}

    return again
