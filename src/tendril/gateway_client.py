"""The one HTTP client of the gateway (`tendril api`): base URL, token, timeouts and retries in one place.

What is retried, with exponential back-off (tenacity), up to ``attempts`` tries:

- a connection that could not be made (nothing was sent, so any request may go again);
- 503, the gateway's "not now" (its upload cap, with Retry-After, which is honoured): the request
  was not handled;
- for an idempotent request (GET, PUT, DELETE, or one marked so, as a policy upload is: the gateway
  deduplicates by checksum), any other transport failure (timeouts, a dropped connection) and any 5xx.

What is not: a 4xx (or 3xx) raises :class:`GatewayRefused` at once, with the status and a short
excerpt of the body. Retries that run out, and a failure that may not be retried (a 500 to POST
/runs may have started the run), raise :class:`GatewayUnavailable`. Both are :class:`GatewayError`,
a ``RuntimeError``, and carry ``status`` (None when the gateway never answered) and ``reason``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import httpx
from tenacity import RetryCallState, Retrying, retry_if_exception, stop_after_attempt, wait_exponential

from .errors import InputError
from .policy_file import PolicyFile
from .run_checkpoint import LEARNER_HEADER, MAX_CHECKPOINT_BYTES

log = logging.getLogger("tendril.gateway_client")

EXCERPT_CHARS = 300  # of a refusal's body, in the error's message
IDEMPOTENT_METHODS = frozenset({"GET", "HEAD", "OPTIONS", "PUT", "DELETE"})


class GatewayError(RuntimeError):
    """A request the gateway did not carry out; ``status`` is None when it never answered.

    ``reason`` is the cause alone: the transport's error, or the status and ``excerpt`` of the body.
    """

    def __init__(self, message: str, *, method: str, path: str, status: int | None = None, excerpt: str = "",
                 reason: str = ""):
        super().__init__(message)
        self.method, self.path, self.status, self.excerpt = method, path, status, excerpt
        self.reason = reason or message

    def reworded(self, message: str) -> GatewayError:
        """The same failure (same type and fields) told in a caller's words."""
        return type(self)(message, method=self.method, path=self.path, status=self.status, excerpt=self.excerpt,
                          reason=self.reason)


class GatewayRefused(GatewayError):
    """The gateway answered with a status that retrying cannot change (a 4xx): not retried."""


class GatewayUnavailable(GatewayError):
    """No answer, or only 5xx, within the attempts."""


class _Retry(Exception):
    """One attempt that may be tried again: the transport error or the 5xx answer it met."""

    def __init__(self, error: GatewayError, retry_after_s: float | None = None):
        super().__init__(str(error))
        self.error, self.retry_after_s = error, retry_after_s


class GatewayClient:
    """The gateway at ``base_url``, with ``token`` sent as a Bearer token; a context manager.

    ``sleep`` and ``transport`` are for tests (a clock that does not wait, an httpx.MockTransport).
    """

    def __init__(self, base_url: str, token: str | None = None, *, timeout_s: float = 10.0, attempts: int = 5,
                 first_delay_s: float = 0.2, max_delay_s: float = 5.0, sleep: Callable[[float], None] = time.sleep,
                 transport: httpx.BaseTransport | None = None):
        if attempts < 1:
            raise ValueError("attempts must be at least 1")
        self.base_url = base_url.rstrip("/")
        self.attempts, self.first_delay_s, self.max_delay_s, self._sleep = attempts, first_delay_s, max_delay_s, sleep
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout_s, transport=transport)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> GatewayClient:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # the one request: everything below goes through here

    def request(self, method: str, path: str, *, json: Any = None, content: bytes | str | None = None,
                headers: dict[str, str] | None = None, idempotent: bool | None = None,
                attempts: int | None = None) -> httpx.Response:
        """The 2xx answer to METHOD PATH, retried as the module says; else GatewayRefused or GatewayUnavailable."""
        method = method.upper()
        safe = method in IDEMPOTENT_METHODS if idempotent is None else idempotent
        try:
            return self._retrying(attempts)(self._attempt, method, path, safe, json=json, content=content,
                                            headers=headers)
        except _Retry as last:
            raise last.error from None

    def _retrying(self, attempts: int | None) -> Retrying:
        """The retry policy of the module docstring: what raises _Retry goes again, with back-off."""
        exponential = wait_exponential(multiplier=self.first_delay_s, max=self.max_delay_s)

        def wait(state: RetryCallState) -> float:
            retry_after = getattr(state.outcome.exception(), "retry_after_s", None)
            return exponential(state) if retry_after is None else min(max(retry_after, 0.0), self.max_delay_s)

        def before_sleep(state: RetryCallState) -> None:
            log.warning("gateway at %s: %s; retrying", self.base_url, state.outcome.exception())

        return Retrying(stop=stop_after_attempt(attempts or self.attempts), wait=wait, sleep=self._sleep,
                        retry=retry_if_exception(lambda exc: isinstance(exc, _Retry)),
                        before_sleep=before_sleep, reraise=True)

    def _attempt(self, method: str, path: str, safe: bool, **how: Any) -> httpx.Response:
        try:
            response = self._http.request(method, path, **how)
        except httpx.HTTPError as exc:
            error = GatewayUnavailable(f"{method} {path}: the gateway does not answer ({exc})", method=method,
                                       path=path, reason=str(exc))
            if isinstance(exc, httpx.ConnectError | httpx.ConnectTimeout) or safe:
                raise _Retry(error) from exc
            raise error from None
        if response.is_success:
            return response
        status, excerpt = response.status_code, response.text[:EXCERPT_CHARS]
        fields = {"method": method, "path": path, "status": status, "excerpt": excerpt, "reason": f"{status} {excerpt}"}
        message = f"{method} {path} failed: {status} {excerpt}"
        if status == 503 or (safe and status >= 500):
            raise _Retry(GatewayUnavailable(message, **fields), _retry_after(response))
        raise (GatewayUnavailable if status >= 500 else GatewayRefused)(message, **fields)  # not to be sent again

    def get_json(self, path: str, **how: Any) -> Any:
        return _json(self.request("GET", path, **how))

    def post_json(self, path: str, body: Any, **how: Any) -> Any:
        return _json(self.request("POST", path, json=body, **how))

    # what the callers need

    def health(self, attempts: int | None = None) -> dict[str, Any]:
        """GET /health: the gateway's status (``status`` is "ok" when it is), version and policy count."""
        return self.get_json("/health", attempts=attempts)

    def wait_healthy(self, timeout_s: float = 60.0, while_waiting: Callable[[], None] | None = None,
                     interval_s: float = 0.2) -> None:
        """Until GET /health answers 200; ``while_waiting`` runs before each try (to give up early by raising)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if while_waiting is not None:
                while_waiting()
            try:
                self.request("GET", "/health", attempts=1)
                return
            except GatewayError:
                pass
            self._sleep(interval_s)
        raise GatewayUnavailable(f"the gateway did not answer /health within {timeout_s} s", method="GET",
                                 path="/health")

    def upload_policy(self, policy: PolicyFile) -> int:
        """POST /policies (the write or upload token); the id the gateway stored it under (an equal one's if any)."""
        try:
            response = self.request("POST", "/policies", content=policy.model_dump_json(),
                                    headers={"Content-Type": "application/json"}, idempotent=True)
        except GatewayRefused as exc:
            raise exc.reworded(f"the gateway refused the policy: {exc.reason}") from None
        except GatewayUnavailable as exc:
            raise exc.reworded(f"the gateway at {self.base_url} did not take the policy after {self.attempts} "
                               f"attempts (last: {exc.reason})") from None
        return int(_json(response)["id"])

    def fetch_policy(self, policy: str, scenario: str) -> PolicyFile:
        """A policy by numeric id, or by alias (``latest``, ``production``, a tag) in ``scenario``."""
        path = f"/policies/{policy}/download" if policy.isdigit() else f"/deployments/{scenario}/{policy}"
        try:
            response = self.request("GET", path)
        except GatewayError as exc:
            if exc.status is None:
                raise exc.reworded(f"cannot reach the gateway at {self.base_url}: {exc.reason}") from None
            raise exc.reworded(f"the gateway has no policy {policy!r} for scenario {scenario!r}: {exc.reason}") from None
        return PolicyFile.model_validate_json(response.content)

    def put_checkpoint(self, run_id: str, learner: str, body: bytes, attempts: int | None = None) -> dict[str, Any]:
        """PUT /runs/{id}/checkpoint as ``learner`` (who must be the run's assignee): what the gateway kept,
        ``{"run_id", "seq", "stored"}`` (``stored`` false: it has a newer one, of ``seq``)."""
        return _json(self.request("PUT", f"/runs/{run_id}/checkpoint", content=body, attempts=attempts,
                                  headers={"Content-Type": "application/json", LEARNER_HEADER: learner}))

    def get_checkpoint(self, run_id: str, max_bytes: int = MAX_CHECKPOINT_BYTES,
                       attempts: int | None = None) -> bytes | None:
        """GET /runs/{id}/checkpoint: its bytes (read up to ``max_bytes``, InputError beyond), None if it has none
        (404). Retried as any GET; GatewayRefused for another 4xx, GatewayUnavailable when retries run out."""
        try:
            return self._retrying(attempts)(self._checkpoint_once, run_id, max_bytes)
        except _Retry as last:
            raise last.error from None

    def _checkpoint_once(self, run_id: str, max_bytes: int) -> bytes | None:
        path = f"/runs/{run_id}/checkpoint"
        try:
            with self._http.stream("GET", path) as response:
                if response.status_code == 404:
                    return None
                if not response.is_success:
                    status = response.status_code
                    excerpt = response.read()[:EXCERPT_CHARS].decode(errors="replace")
                    fields = {"method": "GET", "path": path, "status": status, "excerpt": excerpt,
                              "reason": f"{status} {excerpt}"}
                    message = f"GET {path} failed: {status} {excerpt}"
                    if status >= 500:
                        raise _Retry(GatewayUnavailable(message, **fields), _retry_after(response))
                    raise GatewayRefused(message, **fields)
                declared = response.headers.get("Content-Length", "0")
                if not declared.isdigit() or int(declared) > max_bytes:
                    raise InputError(f"the checkpoint of run {run_id} is {declared} bytes, over the {max_bytes} "
                                     "allowed")
                chunks, size = [], 0
                for chunk in response.iter_bytes():
                    size += len(chunk)
                    if size > max_bytes:
                        raise InputError(f"the checkpoint of run {run_id} is over the {max_bytes} bytes allowed")
                    chunks.append(chunk)
        except httpx.HTTPError as exc:
            raise _Retry(GatewayUnavailable(f"GET {path}: the gateway does not answer ({exc})", method="GET",
                                            path=path, reason=str(exc))) from exc
        return b"".join(chunks)


def _retry_after(response: httpx.Response) -> float | None:
    try:
        return float(response.headers["Retry-After"])
    except (KeyError, ValueError):
        return None  # absent, or an HTTP date: the back-off decides


def _json(response: httpx.Response) -> Any:
    try:
        return response.json()
    except ValueError:
        request, excerpt = response.request, response.text[:EXCERPT_CHARS]
        raise GatewayError(f"{request.method} {request.url.path}: the gateway's answer is not JSON: {excerpt}",
                           method=request.method, path=request.url.path, status=response.status_code,
                           excerpt=excerpt) from None
