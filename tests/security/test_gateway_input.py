"""The gateway treats every byte from the network as hostile: identity and size are checked from
the headers before a body is read, a body must arrive in time, uploads in flight are bounded, and
what a policy file names (robot ids, theta history, file names) is checked or encoded."""

import http.client
import json
import re
import select
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from urllib.parse import unquote

import httpx
import numpy as np
import pytest
from tests.helpers.gateway import AUTH, api_settings, free_port, gateway_process, train_policy
from fastapi.testclient import TestClient
from tendril.api.app import create_app
from tendril.api.errors import MAX_LISTED_ERRORS
from tendril.api.settings import MIB, ApiSettings

from tendril.policy_file import MAX_THETA_HISTORY, PolicyFile, build_policy_file

BODY_TIMEOUT_S = 3  # long enough for a held upload to finish on a busy machine, short for the trickle test
MAX_UPLOADS = 2
JSON = {"Content-Type": "application/json"}


def clear_gateway_environment(patch: pytest.MonkeyPatch) -> None:
    """The developer's own TENDRIL_API_* settings must not change what a test sees."""
    for name in ApiSettings.model_fields:
        patch.delenv(f"TENDRIL_{name.upper()}", raising=False)


@pytest.fixture(autouse=True)
def no_gateway_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    clear_gateway_environment(monkeypatch)


@pytest.fixture(scope="module")
def policy() -> PolicyFile:
    return train_policy()


@pytest.fixture(scope="module")
def gateway(tmp_path_factory) -> Iterator[int]:
    """One `tendril api` process for the tests that need real sockets; its port."""
    port = free_port()
    with pytest.MonkeyPatch.context() as patch:
        clear_gateway_environment(patch)
        patch.setenv("TENDRIL_API_BODY_TIMEOUT_S", str(BODY_TIMEOUT_S))
        patch.setenv("TENDRIL_API_MAX_UPLOADS", str(MAX_UPLOADS))
        with gateway_process(tmp_path_factory.mktemp("gateway") / "registry.db", port):
            yield port


@contextmanager
def local_client(tmp_path, **overrides) -> Iterator[TestClient]:
    with TestClient(create_app(api_settings(tmp_path, **overrides))) as client:
        yield client


def variant(policy: PolicyFile, run_id: str, executions: int = 1) -> bytes:
    """A distinct policy (its own run id); many executions make it big and slow to parse."""
    return policy.model_copy(update={"provenance": policy.provenance.model_copy(update={"run_id": run_id}),
                                     "executions": policy.executions[:1] * executions}).model_dump_json().encode()


def send_head(port: int, method: str, path: str, headers: dict[str, str]) -> socket.socket:
    """A connection that has sent a request's headers and nothing of its body."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", *(f"{k}: {v}" for k, v in headers.items())]
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    return sock


def read_reply(sock: socket.socket, timeout: float) -> tuple[http.client.HTTPResponse, dict]:
    sock.settimeout(timeout)
    reply = http.client.HTTPResponse(sock)
    try:
        reply.begin()
    except TimeoutError:
        pytest.fail(f"no answer within {timeout} s: the gateway is waiting for the body")
    return reply, json.loads(reply.read())


@pytest.mark.parametrize("authorization, status", [(None, 401), ("Bearer wrong-token", 403), ("Basic abc", 401)])
@pytest.mark.parametrize("method, path", [("POST", "/policies"), ("PUT", "/aliases/planar/prod"),
                                          ("DELETE", "/policies/1/tags/x"), ("POST", "/runs")])
def test_a_write_is_refused_from_its_headers_before_its_body(gateway, method, path, authorization, status):
    headers = {**JSON, "Content-Length": str(8 * MIB)}  # 8 MiB announced, not one byte of it sent
    if authorization is not None:
        headers["Authorization"] = authorization
    with send_head(gateway, method, path, headers) as sock:
        reply, body = read_reply(sock, timeout=2.0)
        assert reply.status == status, body
        assert reply.getheader("Connection") == "close"  # the gateway will not wait for the body either
        assert sock.recv(1) == b""
    if status == 401:
        assert reply.getheader("WWW-Authenticate") == "Bearer" and "Authorization: Bearer" in body["detail"]
    else:
        assert body["detail"] == "the bearer token is wrong"


def test_with_the_token_the_gateway_waits_for_the_body_then_gives_up_with_408(gateway):
    with send_head(gateway, "POST", "/policies", {**AUTH, **JSON, "Content-Length": "1000"}) as sock:
        started = time.monotonic()
        # one byte every 0.2 s: each arrives long before any per-read timeout would fire
        while not select.select([sock], [], [], 0.2)[0]:
            assert time.monotonic() - started < BODY_TIMEOUT_S + 10, "the gateway never gave up on the body"
            sock.sendall(b" ")
        waited = time.monotonic() - started
        reply, body = read_reply(sock, timeout=2.0)
    assert reply.status == 408 and "TENDRIL_API_BODY_TIMEOUT_S" in body["detail"], body
    assert waited >= BODY_TIMEOUT_S - 0.3  # the token passed, so the gateway did wait for the body


def test_uploads_beyond_the_cap_get_503_with_retry_after(gateway, policy):
    url = f"http://127.0.0.1:{gateway}/policies"
    held = [variant(policy, f"held-{i}") for i in range(MAX_UPLOADS)]
    holders = [send_head(gateway, "POST", "/policies", {**AUTH, **JSON, "Content-Length": str(len(b))}) for b in held]
    try:
        for sock, body in zip(holders, held):
            sock.sendall(body[:100])  # both uploads are now in flight, waiting for the rest
        deadline, reply = time.monotonic() + 5, None
        while time.monotonic() < deadline:  # the gateway counts them once it has read their headers
            reply = httpx.post(url, content=b"{}", headers={**AUTH, **JSON})
            if reply.status_code == 503:
                break
            assert reply.status_code == 422, reply.text  # it got a slot: "{}" is no policy
        assert reply.status_code == 503, reply.text
        assert reply.headers["Retry-After"] == "1" and "TENDRIL_API_MAX_UPLOADS" in reply.json()["detail"]
        for sock, body in zip(holders, held):  # the held uploads were not harmed by the refusals
            sock.sendall(body[100:])
            assert read_reply(sock, timeout=10.0)[0].status == 201
    finally:
        for sock in holders:
            sock.close()
    assert httpx.post(url, content=b"{}", headers={**AUTH, **JSON}).status_code == 422  # the slots are free again


def test_health_answers_fast_while_big_uploads_are_parsed(gateway, policy):
    url = f"http://127.0.0.1:{gateway}"
    # 25,000 executions: about 3.6 MB of small numbers, the slowest kind of body to parse and store
    bodies = [[variant(policy, f"big-{k}-{i}", executions=25_000) for i in range(3)] for k in range(MAX_UPLOADS)]
    stored: list[int] = []

    def upload(mine: list[bytes]) -> None:
        with httpx.Client(timeout=60) as http:
            for body in mine:
                reply = http.post(f"{url}/policies", content=body, headers={**AUTH, **JSON})
                while reply.status_code == 503:  # a slot of the other uploader's last request not yet freed
                    time.sleep(float(reply.headers["Retry-After"]))
                    reply = http.post(f"{url}/policies", content=body, headers={**AUTH, **JSON})
                stored.append(reply.status_code)

    uploaders = [threading.Thread(target=upload, args=(mine,)) for mine in bodies]
    for thread in uploaders:
        thread.start()
    waits = []
    with httpx.Client(timeout=30) as http:
        while any(thread.is_alive() for thread in uploaders):
            started = time.monotonic()
            assert http.get(f"{url}/health").status_code == 200
            waits.append(time.monotonic() - started)
            time.sleep(0.05)
    for thread in uploaders:
        thread.join()
    assert stored == [201] * 3 * MAX_UPLOADS
    assert len(waits) >= 5 and max(waits) < 1.0, f"/health took up to {max(waits):.2f} s ({len(waits)} probes)"


@pytest.mark.parametrize("required", [False, True])
def test_the_api_docs_are_reads(tmp_path, required):
    with local_client(tmp_path, api_read_token_required=required) as client:
        for path in ("/docs", "/redoc", "/openapi.json"):
            assert client.get(path).status_code == (401 if required else 200), path
            assert client.get(path, headers={"Authorization": "Bearer wrong"}).status_code == (403 if required else 200)
            assert client.get(path, headers=AUTH).status_code == 200, path
        assert "/openapi.json" in client.get("/docs", headers=AUTH).text
        upload = client.get("/openapi.json", headers=AUTH).json()["paths"]["/policies"]["post"]
        assert upload["requestBody"]["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/PolicyFile"}


@pytest.mark.parametrize("robot", ["../../x", "a/b", "", "tendril 1", "-x", "x" * 65, "r\u00f6bot"])
def test_a_policy_naming_a_bad_robot_id_is_refused(tmp_path, policy, robot):
    data = json.loads(policy.model_dump_json())
    data["provenance"]["robot"] = ["tendril-1", robot]
    with local_client(tmp_path) as client:
        reply = client.post("/policies", json=data, headers=AUTH)
        assert reply.status_code == 422, reply.text
        assert f"body.provenance.robot: robot id {robot!r} is not allowed" in reply.json()["detail"]
        assert client.get("/policies").json() == {"policies": []}


def test_the_download_file_name_follows_rfc_6266(tmp_path, policy):
    with local_client(tmp_path) as client:
        plain = client.post("/policies", content=policy.model_dump_json(), headers={**AUTH, **JSON}).json()["id"]
        assert client.get(f"/policies/{plain}/download").headers["Content-Disposition"] == (
            "attachment; filename=\"planar-tendril-1-v1.json\"; filename*=UTF-8''planar-tendril-1-v1.json")
        # a row stored before robot ids were checked: model_copy skips validation, as an old database would
        robot = 'r\u00f6bot"\r\n;x'
        legacy = policy.model_copy(update={"provenance": policy.provenance.model_copy(update={"robot": [robot]})})
        meta, _ = client.app.state.registry.policies.add(legacy)
        header = client.get(f"/policies/{meta.id}/download").headers["Content-Disposition"]
    assert header.isascii() and "\r" not in header and "\n" not in header
    assert 'filename="planar-r_bot____x-v1.json";' in header  # the fallback: no quote, no CR LF, no ';'
    encoded = re.fullmatch(r'attachment; filename="[^"]*"; filename\*=UTF-8\'\'([A-Za-z0-9!#$&+.^_`|~%-]+)', header)
    assert encoded is not None, header  # RFC 5987: only attr-chars and %XX
    assert unquote(encoded[1], errors="strict") == f"planar-{robot}-v1.json"  # filename* carries the exact name


def rebuilt(policy: PolicyFile, history: np.ndarray) -> PolicyFile:
    """The policy as build_policy_file makes it, with a run of len(history) - 1 iterations."""
    executions = policy.executions
    provenance = policy.provenance.model_copy(update={"iterations": len(history) - 1})
    return build_policy_file(policy.scenario, np.array([e.theta for e in executions]),
                             np.array([e.w for e in executions]), [policy.feature_memory()] * len(executions),
                             [e.start_state for e in executions], [e.final_state for e in executions], history,
                             provenance)


def test_a_long_theta_history_is_downsampled_to_the_bound(policy):
    history = np.random.default_rng(0).normal(size=(1_000_001, 3))
    built = rebuilt(policy, history)
    points = np.asarray(built.theta_history)
    assert len(points) == MAX_THETA_HISTORY
    assert np.array_equal(points[0], history[0]) and np.array_equal(points[-1], history[-1])
    iterations = built.theta_iterations()
    assert iterations[0] == 0 and iterations[-1] == 1_000_000 and np.all(np.diff(iterations) > 0)
    assert np.array_equal(points, history[iterations])  # each point is the history at its stated iteration
    assert len(built.model_dump_json()) < ApiSettings().api_max_body_bytes
    short = rebuilt(policy, history[:301])
    assert np.array_equal(np.asarray(short.theta_history), history[:301]) and short.theta_iterations() == list(range(301))


def test_a_downsampled_history_is_served_and_drawn_against_its_iterations(tmp_path, policy):
    from tendril.api.figures import theta_plot

    built = rebuilt(policy, np.random.default_rng(1).normal(size=(100_001, 3)))
    assert built.provenance.iterations == 100_000
    with local_client(tmp_path) as client:
        stored = client.post("/policies", content=built.model_dump_json(),
                             headers={**AUTH, "Content-Type": "application/json"}).json()
        theta = client.get(f"/policies/{stored['id']}/theta").json()
    assert len(theta["iterations"]) == len(theta["theta_history"]) == MAX_THETA_HISTORY
    assert theta["iterations"][0] == 0 and theta["iterations"][-1] == 100_000
    ticks = [float(t) for t in re.findall(r'class="tick" x="[^"]+" y="[^"]+" text-anchor="middle">([^<]+)<',
                                         theta_plot(built))]
    assert max(ticks) >= 90_000, ticks  # the x axis is iterations, not point numbers


def test_a_file_with_too_long_a_theta_history_is_refused(tmp_path, policy):
    data = json.loads(policy.model_dump_json())
    data["theta_history"] = [[0.0, 0.0, 0.0]] * (MAX_THETA_HISTORY + 1)
    message = f"theta_history has {MAX_THETA_HISTORY + 1} points; a policy file keeps at most {MAX_THETA_HISTORY}"
    with pytest.raises(ValueError, match=message):
        PolicyFile.model_validate(data)
    with local_client(tmp_path) as client:
        reply = client.post("/policies", json=data, headers=AUTH)
    assert reply.status_code == 422 and message in reply.json()["detail"], reply.text


@pytest.mark.parametrize("value", ['"\\ud800"', "NaN"])
def test_a_lattice_that_cannot_be_stored_is_refused_not_a_server_error(tmp_path, policy, value):
    body = policy.model_dump_json().replace('"lattice":{', f'"lattice":{{"extra":{value},', 1)
    with local_client(tmp_path) as client:
        reply = client.post("/policies", content=body, headers={**AUTH, **JSON})
    assert reply.status_code == 422 and "body.lattice" in reply.json()["detail"], reply.text


def test_a_body_with_many_errors_gets_a_bounded_answer(tmp_path, policy):
    data = json.loads(policy.model_dump_json())
    data["executions"] = [{**data["executions"][0], "start_state": -1}] * 5000  # 5000 errors
    with local_client(tmp_path) as client:
        reply = client.post("/policies", json=data, headers=AUTH)
    assert reply.status_code == 422
    listed = reply.json()["errors"]
    assert len(listed) == MAX_LISTED_ERRORS + 1 and listed[-1] == f"... and {5000 - MAX_LISTED_ERRORS} more"
    assert listed[0] == "body.executions.0.start_state: Input should be greater than or equal to 0"


@pytest.mark.parametrize("content_type, status", [(None, 415), ("text/plain", 415),
                                                  ("application/json; charset=utf-8", 201),
                                                  ("application/merge-patch+json", 201)])
def test_an_upload_takes_the_content_types_every_other_body_takes(tmp_path, policy, content_type, status):
    """POST /policies parses its body itself (in a worker thread): it must agree with FastAPI's parsing."""
    headers = AUTH if content_type is None else {**AUTH, "Content-Type": content_type}
    with local_client(tmp_path) as client:
        assert client.post("/policies", content=policy.model_dump_json(), headers=headers).status_code == status
        first = client.post("/policies", content=variant(policy, "other"), headers={**AUTH, **JSON}).json()["id"]
        tags = client.post(f"/policies/{first}/tags", content='{"tags": ["t"]}', headers=headers)
        assert tags.status_code == (415 if status == 415 else 200), tags.text


def test_the_upload_token_uploads_policies_and_nothing_else(tmp_path, policy):
    upload = {"Authorization": "Bearer learners-only", "Content-Type": "application/json"}
    with local_client(tmp_path, api_upload_token="learners-only") as client:
        stored = client.post("/policies", content=variant(policy, "up-1"), headers=upload)
        assert stored.status_code == 201, stored.text
        # what a stolen learner must not do: start runs, re-point aliases, tag policies
        for method, path, body in (("POST", "/runs", {"scenario": "planar", "iterations": 10}),
                                   ("PUT", "/aliases/planar/production", {"policy_id": stored.json()["id"]}),
                                   ("POST", f"/policies/{stored.json()['id']}/tags", {"tags": ["x"]})):
            reply = client.request(method, path, json=body, headers=upload)
            assert reply.status_code == 403 and "upload token" in reply.text, (path, reply.text)
        # the full token still does everything
        assert client.put("/aliases/planar/production", json={"policy_id": stored.json()["id"]},
                          headers=AUTH).status_code == 200
