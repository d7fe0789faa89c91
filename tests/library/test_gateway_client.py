"""tendril.gateway_client against a tiny real HTTP server: what is retried, what is not, and the token sent."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import pytest

from tendril.gateway_client import EXCERPT_CHARS, GatewayClient, GatewayRefused, GatewayUnavailable
from tendril.policy_file import PolicyFile
from tendril.processes import free_port

from .test_policy_file import make_policy

TOKEN = "client-test-token"


class Gateway:
    """A server on ``port`` that answers each request with the next of ``answers`` (status, body, headers);
    the last answer repeats. It records the method, path, headers and body of every request."""

    def __init__(self, answers, port: int | None = None):
        self.answers, self.seen = list(answers), []
        gateway = self

        class Handler(BaseHTTPRequestHandler):
            def _answer(self):
                length = int(self.headers.get("Content-Length") or 0)
                gateway.seen.append((self.command, self.path, dict(self.headers), self.rfile.read(length)))
                status, body, headers = gateway.answers.pop(0) if len(gateway.answers) > 1 else gateway.answers[0]
                data = body.encode() if isinstance(body, str) else json.dumps(body).encode()
                self.send_response(status)
                for name, value in {"Content-Type": "application/json", **headers}.items():
                    self.send_header(name, value)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            do_GET = do_POST = _answer

            def log_message(self, *_):
                pass

        self.handler, self.port = Handler, port

    def __enter__(self) -> Gateway:  # binds only now: until then a connection to ``port`` is refused
        self.server = ThreadingHTTPServer(("127.0.0.1", self.port or 0), self.handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return self

    def __exit__(self, *_):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture(scope="module")
def policy(planar, paper_env) -> PolicyFile:
    return make_policy(planar, paper_env)[1]


def no_wait(_seconds: float) -> None:
    pass


def test_an_upload_refused_by_the_upload_cap_is_retried_until_taken(policy):
    busy = (503, {"detail": "2 uploads are being handled"}, {"Retry-After": "1"})
    waits = []
    with Gateway([busy, busy, (201, {"id": 7}, {})]) as gateway, \
            GatewayClient(gateway.url, TOKEN, attempts=5, sleep=waits.append) as client:
        assert client.upload_policy(policy) == 7
    assert [(method, path) for method, path, _, _ in gateway.seen] == [("POST", "/policies")] * 3
    assert waits == [1.0, 1.0]  # Retry-After, honoured
    for _, _, headers, body in gateway.seen:  # the token, and the same policy, each time
        assert headers["Authorization"] == f"Bearer {TOKEN}"
        assert headers["Content-Type"] == "application/json"
        assert PolicyFile.model_validate_json(body) == policy


def test_a_refused_connection_is_retried_until_the_gateway_is_up():
    port = free_port()  # nothing listens there yet
    gateway = Gateway([(200, {"status": "ok", "policies": 0}, {})], port=port)
    waits = []

    def start_the_gateway_then_wait(seconds: float) -> None:
        if not waits:
            gateway.__enter__()
        waits.append(seconds)

    with GatewayClient(f"http://127.0.0.1:{port}/", TOKEN, attempts=4, first_delay_s=0.1,
                       sleep=start_the_gateway_then_wait) as client:
        try:
            assert client.health()["status"] == "ok"
        finally:
            gateway.__exit__()
    assert waits == [0.1]  # one refused connection, one back-off, then the answer
    assert gateway.seen[0][2]["Authorization"] == f"Bearer {TOKEN}"


def test_retries_that_run_out_say_so_with_the_last_failure(policy):
    with Gateway([(500, "database is locked", {})]) as gateway, \
            GatewayClient(gateway.url, TOKEN, attempts=3, sleep=no_wait) as client:
        with pytest.raises(GatewayUnavailable, match=r"did not take the policy after 3 attempts") as caught:
            client.upload_policy(policy)
    assert caught.value.status == 500 and "database is locked" in str(caught.value)
    assert len(gateway.seen) == 3


def test_a_4xx_is_not_retried_and_says_the_status_and_a_short_excerpt(policy):
    body = "bad token " + "x" * 2000
    with Gateway([(403, body, {"Content-Type": "text/plain"})]) as gateway, \
            GatewayClient(gateway.url, "wrong", attempts=5, sleep=no_wait) as client:
        with pytest.raises(GatewayRefused, match=r"the gateway refused the policy: 403 bad token x+$") as caught:
            client.upload_policy(policy)
        with pytest.raises(GatewayRefused, match=r"^GET /policies/9/table failed: 403 bad token"):
            client.get_json("/policies/9/table")
    assert caught.value.status == 403 and caught.value.excerpt == body[:EXCERPT_CHARS]
    assert len(gateway.seen) == 2  # one request each: no retry


def test_no_token_no_authorization_header():
    with Gateway([(200, {"status": "ok"}, {})]) as gateway, GatewayClient(gateway.url, None) as client:
        client.health()
    assert "Authorization" not in gateway.seen[0][2]


def test_a_run_is_not_posted_twice_after_a_5xx_but_is_after_a_503():
    """POST /runs is not idempotent: a 500 may have started the run, a 503 (not handled) did not."""
    calls = []

    def answer(request: httpx.Request) -> httpx.Response:
        calls.append(request.url.path)
        return httpx.Response(503 if len(calls) == 1 else 500, text="boom")

    with GatewayClient("http://gateway", TOKEN, attempts=5, sleep=no_wait,
                       transport=httpx.MockTransport(answer)) as client:
        with pytest.raises(GatewayUnavailable, match=r"^POST /runs failed: 500 boom$"):
            client.post_json("/runs", {"scenario": "planar"})
    assert calls == ["/runs", "/runs"]


def test_fetch_by_id_or_alias_and_the_messages_of_deploy(policy):
    paths = []

    def answer(request: httpx.Request) -> httpx.Response:
        paths.append(request.url.path)
        if request.url.path.endswith("/missing"):
            return httpx.Response(404, json={"detail": "no alias missing"})
        return httpx.Response(200, content=policy.model_dump_json())

    with GatewayClient("http://gateway", TOKEN, transport=httpx.MockTransport(answer)) as client:
        assert client.fetch_policy("12", "planar") == policy
        assert client.fetch_policy("production", "planar") == policy
        with pytest.raises(GatewayRefused, match=r"the gateway has no policy 'missing' for scenario 'planar': 404"):
            client.fetch_policy("missing", "planar")
    assert paths == ["/policies/12/download", "/deployments/planar/production", "/deployments/planar/missing"]
    with GatewayClient(f"http://127.0.0.1:{free_port()}", attempts=2, sleep=no_wait) as client:
        with pytest.raises(GatewayUnavailable, match=r"^cannot reach the gateway at http://127\.0\.0\.1:\d+: "):
            client.fetch_policy("latest", "planar")


def test_wait_healthy_checks_between_tries_and_gives_up():
    answers = [(503, "starting", {}), (503, "starting", {}), (200, {"status": "ok"}, {})]
    checks = []
    with Gateway(answers) as gateway, GatewayClient(gateway.url, sleep=no_wait) as client:
        client.wait_healthy(30.0, while_waiting=lambda: checks.append(1))
    assert len(checks) == len(gateway.seen) == 3

    def child_died() -> None:
        raise RuntimeError("api exited with code 1")

    with GatewayClient(f"http://127.0.0.1:{free_port()}") as client:
        with pytest.raises(RuntimeError, match="api exited"):
            client.wait_healthy(30.0, while_waiting=child_died)
        with pytest.raises(GatewayUnavailable, match=r"did not answer /health within 0\.3 s"):
            client.wait_healthy(0.3, interval_s=0.05)
