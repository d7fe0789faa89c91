"""The compose deployment for real: the image built, the stack up, a run trained, robots and the
gateway restarted, the registry kept across down and up.

Needs a Docker engine and the compose plugin; without them it skips and says why, unless
TENDRIL_REQUIRE_DOCKER=1 (CI), which makes the skip a failure. The router comes from the project's
image (deploy/compose.project-router.yml), since this kind of machine reaches no registry.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import httpx
import pytest

from tendril.processes import free_port
from tests.helpers.compose import DEPLOY, REPO

pytestmark = pytest.mark.container

IMAGE = os.environ.get("TENDRIL_TEST_IMAGE", "tendril:compose-test")
UP_TIMEOUT_S = 900  # two robots' renderers and a router, each waiting for the one before to be healthy
RUN_TIMEOUT_S = 600


def docker_problem() -> str | None:
    """Why no compose stack can run here, or None."""
    if shutil.which("docker") is None:
        return "no docker command (apt-get install docker.io)"
    if subprocess.run(["docker", "info"], capture_output=True, timeout=60).returncode != 0:
        return "no Docker engine answers (start dockerd)"
    if subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=60).returncode != 0:
        return "no compose plugin (`docker compose version` fails; docs/deploy.md says where to get it)"
    return None


def log(message: str) -> None:
    print(f"[compose] {message}", file=sys.stderr, flush=True)


@dataclass
class Stack:
    project: str
    env: dict[str, str]
    url: str
    token: str

    def compose(self, *args: str, timeout: float = 300, check: bool = True) -> subprocess.CompletedProcess:
        argv = ["docker", "compose", "-p", self.project, "-f", str(DEPLOY / "docker-compose.yml"),
                "-f", str(DEPLOY / "compose.project-router.yml"), *args]
        done = subprocess.run(argv, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and done.returncode != 0:
            raise AssertionError(f"{' '.join(argv[4:])} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
        return done

    def up(self) -> float:
        start = time.monotonic()
        done = self.compose("up", "-d", "--wait", "--scale", "robot_sim=2", timeout=UP_TIMEOUT_S, check=False)
        if done.returncode != 0:
            logs = self.compose("logs", "--no-color", "--tail", "40", check=False)
            raise AssertionError(f"the stack did not become healthy:\n{done.stderr}\n{logs.stdout[-6000:]}")
        return time.monotonic() - start

    def http(self) -> httpx.Client:
        # a new connection per request: behind docker-proxy a keep-alive connection the gateway has
        # closed while idle still looks open, and the next request on it meets "Server disconnected"
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}, timeout=30,
                            limits=httpx.Limits(max_keepalive_connections=0))


@pytest.fixture(scope="module")
def image() -> str:
    problem = docker_problem()
    if problem is not None:
        if os.environ.get("TENDRIL_REQUIRE_DOCKER") == "1":
            pytest.fail(f"TENDRIL_REQUIRE_DOCKER=1 but {problem}")
        pytest.skip(problem)
    start = time.monotonic()
    built = subprocess.run([str(DEPLOY / "build-image.sh"), IMAGE], cwd=REPO, capture_output=True, text=True,
                           timeout=3600)
    assert built.returncode == 0, f"deploy/build-image.sh failed:\n{built.stdout[-4000:]}\n{built.stderr[-4000:]}"
    log(f"image {IMAGE} built in {time.monotonic() - start:.0f} s")
    yield IMAGE
    if os.environ.get("TENDRIL_KEEP_TEST_IMAGE") != "1":  # vfs keeps every layer whole: gigabytes a build
        subprocess.run(["docker", "image", "rm", "-f", IMAGE], capture_output=True, timeout=300)
        subprocess.run(["docker", "image", "prune", "-f", "--filter", "label=tendril.build-stage=wheel"],
                       capture_output=True, timeout=300)


@pytest.fixture(scope="module")
def stack(image: str) -> Iterator[Stack]:
    api_port, router_port = free_port(), free_port()
    token = secrets.token_urlsafe(24)
    env = {**os.environ, "TENDRIL_IMAGE": image, "TENDRIL_API_TOKEN": token,
           "TENDRIL_API_PUBLISH": f"127.0.0.1:{api_port}", "TENDRIL_ROUTER_PUBLISH": f"127.0.0.1:{router_port}"}
    s = Stack(f"tendril-test-{secrets.token_hex(4)}", env, f"http://127.0.0.1:{api_port}", token)
    try:
        log(f"stack healthy in {s.up():.0f} s")
        yield s
    finally:
        s.compose("down", "-v", "--remove-orphans", timeout=300, check=False)


def robot_containers(stack: Stack) -> list[str]:
    return stack.compose("ps", "-q", "robot_sim").stdout.split()


def wait_for_run(http: httpx.Client, run_id: str, on_progress=None) -> dict:
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while time.monotonic() < deadline:
        run = http.get(f"/runs/{run_id}").raise_for_status().json()
        if on_progress is not None:
            on_progress(run)
        if run["status"] in ("succeeded", "failed", "cancelled"):
            return run
        time.sleep(1.0)
    raise AssertionError(f"run {run_id} did not finish within {RUN_TIMEOUT_S} s")


def served_checksums(http: httpx.Client) -> dict[int, str]:
    """Every policy's id and the sha256 of the bytes its download serves."""
    listed = http.get("/policies", params={"limit": 100}).raise_for_status().json()
    items = listed["policies"]
    served = {}
    for item in items:
        body = http.get(f"/policies/{item['id']}/download").raise_for_status().content
        served[item["id"]] = "sha256:" + hashlib.sha256(body).hexdigest()
        assert served[item["id"]] == item["checksum"]
    return served


def test_the_stack_trains_survives_restarts_and_keeps_its_registry(stack: Stack):
    robots = robot_containers(stack)
    assert len(robots) == 2, robots
    with stack.http() as http:
        assert http.get("/health").raise_for_status().json()
        started = time.monotonic()
        answer = http.post("/runs", json={"scenario": "planar", "iterations": 3000, "executions": 4, "seed": 3})
        assert answer.status_code == 201, answer.text
        run_id = answer.json()["id"]
        killed = []

        def kill_one_robot_mid_run(run: dict) -> None:
            # a robot that dies mid-run and comes back (as the restart policy brings back a crashed
            # one): the learner waits for it, resynchronises and goes on
            if not killed and run["status"] == "running" and run["progress"]["iteration"] > 0:
                subprocess.run(["docker", "kill", robots[0]], check=True, capture_output=True, timeout=60)
                killed.append(time.monotonic())
                log(f"killed robot container {robots[0][:12]} at iteration {run['progress']['iteration']}")
                subprocess.run(["docker", "start", robots[0]], check=True, capture_output=True, timeout=120)

        run = wait_for_run(http, run_id, kill_one_robot_mid_run)
        assert killed, "the run finished before a robot could be killed: give it more iterations"
        assert run["status"] == "succeeded", run
        log(f"first policy {time.monotonic() - started:.0f} s after POST /runs")
        policy = http.get(f"/policies/{run['policy_id']}").raise_for_status().json()
        assert policy["run_id"] == run_id and len(policy["policy"]["theta"]) == 3
        before = served_checksums(http)
        assert before[run["policy_id"]] == policy["checksum"]

    stack.compose("restart", "api", timeout=300)
    stack.compose("up", "-d", "--wait", "api", timeout=UP_TIMEOUT_S)  # back to healthy before it is asked
    with stack.http() as http:
        assert served_checksums(http) == before, "the gateway serves other bytes after a restart"

    stack.compose("down", timeout=300)  # the volumes stay
    log(f"stack healthy again in {stack.up():.0f} s")
    with stack.http() as http:
        assert served_checksums(http) == before, "the registry volume lost policies across down and up"
        assert http.get(f"/runs/{run_id}").raise_for_status().json()["status"] == "succeeded"
