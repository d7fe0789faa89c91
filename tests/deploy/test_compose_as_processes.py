"""The compose services, started as plain processes with the compose file's commands and environment.

What docker compose would start, minus the containers: service host names
become 127.0.0.1, container ports become free ones, named volumes become
temporary folders, and `tendril router` stands in for the zenohd image (whose
config file test_compose_matches_services checks). The healthchecks are the
compose file's own commands, run before and after their service is up. A
training run posted to the gateway, naming no robot, is trained on the robot
that the `@hostname` default named, and its policy is served.
"""

import os
import signal
import subprocess
import time

import httpx
import pytest
from tests.helpers.compose import DEPLOY, LocalMapping, command_argv, healthcheck_argv, load_compose, local_argv

from tendril.processes import ProcessGroup, free_port, tendril_command
from tendril.settings import hostname_robot_id

TOKEN = "compose-test-token"
PKI_FOLDERS = {"pki-ca": "ca", "pki-router": "router", "pki-robot": "robot", "pki-learner": "learner",
               "pki-gateway": "gateway", "pki-operator": "operator", "pki-observer": "observer"}


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    root = tmp_path_factory.mktemp("compose")
    compose = load_compose({"TENDRIL_API_TOKEN": TOKEN})
    # the certificate volumes lie under one folder exactly as the certs service mounts them (/pki/<folder>)
    mapping = LocalMapping(
        ports={"router": (7447, free_port()), "api": (8000, free_port())},
        volume_dirs={name: root / "pki" / PKI_FOLDERS[name] if name in PKI_FOLDERS else root / name
                     for name in compose["volumes"]},
        compose=compose,
    )
    for folder in mapping.volume_dirs.values():
        folder.mkdir(parents=True)
    with pytest.MonkeyPatch.context() as patch:
        # a container gets only the variables compose lists: none of this shell's TENDRIL_*
        for key in [k for k in os.environ if k.startswith("TENDRIL_")]:
            patch.delenv(key)
        with ProcessGroup(root / "logs") as group:
            yield compose, mapping, group


def healthcheck(compose, mapping, service_name):
    """The compose healthcheck of a service, run here with the service's environment: (exit code, output)."""
    service = compose["services"][service_name]
    argv = local_argv(healthcheck_argv(service))
    timeout_s = float(service["healthcheck"]["timeout"].removesuffix("s"))
    done = subprocess.run(argv, env={**os.environ, **mapping.env(service_name)}, capture_output=True, text=True,
                          timeout=timeout_s + 30)  # + Python's start-up, which compose counts too, on a slow CI
    return done.returncode, (done.stdout + done.stderr)[-2000:]


def assert_health(compose, mapping, service_name, healthy):
    code, output = healthcheck(compose, mapping, service_name)
    assert code == (0 if healthy else 1), f"{service_name} healthcheck exited {code}: {output}"


def start(group, compose, mapping, service_name, ready):
    argv = local_argv(command_argv(compose["services"][service_name]))
    return group.start(service_name, argv, ready=ready, timeout_s=120, env=mapping.env(service_name))


def test_the_services_come_up_healthy_and_train_a_policy_posted_to_the_gateway(system):
    compose, mapping, group = system
    pki = mapping.volume_dirs["pki-ca"].parent
    # certs: the compose command, its /pki and its bind-mounted base config moved here; it runs to its end
    certs = command_argv(compose["services"]["certs"])
    certs = [str(pki) if arg == "/pki" else str(DEPLOY / "zenoh-router.json5") if arg.startswith("/etc/") else arg
             for arg in certs]
    done = subprocess.run(local_argv(certs), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (mapping.volume_dirs["pki-ca"] / "ca.key").stat().st_mode & 0o777 == 0o600
    assert not any(mapping.volume_dirs["pki-robot"].glob("ca.key")), "a robot's folder holds the CA's key"

    # the router: `tendril router` standing in for zenohd, on the config the certs service wrote
    router_port = mapping.ports["router"][1]
    group.start("router", tendril_command("router", "--listen", f"tls/127.0.0.1:{router_port}", "--zenoh-config",
                                          str(mapping.volume_dirs["pki-router"] / "zenoh.json5")),
                ready="tendril router ready", timeout_s=30)
    router_lines = "\n".join(group.children[-1].lines)
    assert "anyone who reaches it" not in router_lines, "the router runs without TLS or access control"

    # robot_sim: unhealthy until its robot answers, then named after this host
    assert_health(compose, mapping, "robot_sim", healthy=False)
    sim = start(group, compose, mapping, "robot_sim", ready="tendril sim ready")
    ready = next(line for line in sim.lines if "tendril sim ready" in line)
    robot = ready.split()[4]
    assert robot == hostname_robot_id()
    assert "link none" in ready and "scenario planar" in ready
    assert_health(compose, mapping, "robot_sim", healthy=True)

    # api: /health answers once it listens on the port compose gives it
    assert_health(compose, mapping, "api", healthy=False)
    api_url = f"http://127.0.0.1:{mapping.ports['api'][1]}"
    group.start("api", local_argv(command_argv(compose["services"]["api"])), env=mapping.env("api"))
    _wait_until(lambda: healthcheck(compose, mapping, "api")[0] == 0, 60, "the api healthcheck never passed")

    # learner: nobody answers on the jobs key until it runs
    assert_health(compose, mapping, "learner", healthy=False)
    start(group, compose, mapping, "learner", ready="tendril learner ready")
    assert_health(compose, mapping, "learner", healthy=True)

    client = httpx.Client(base_url=api_url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=20)
    assert client.get("/health").json()["writes"] == "token"
    # no robot named: the learner trains on every robot that answers, the one @hostname named
    response = client.post("/runs", json={"scenario": "planar", "iterations": 60, "seed": 3})
    assert response.status_code == 201, response.text
    run_id = response.json()["id"]
    run = _wait_for_run(client, run_id, timeout_s=120)
    assert run["status"] == "succeeded", run

    policy = client.get(f"/policies/{run['policy_id']}/download").json()
    assert policy["provenance"]["run_id"] == run_id and policy["provenance"]["robot"] == [robot]
    assert client.get("/deployments/planar/latest").json()["provenance"]["run_id"] == run_id
    assert httpx.get(f"{api_url}/policies/{run['policy_id']}/download").status_code == 200  # reads need no token

    # the state went where compose mounts its volumes
    assert (mapping.volume_dirs["registry"] / "registry.db").is_file()
    assert (mapping.volume_dirs["runs"] / run_id).is_dir()

    # `docker stop` sends SIGTERM and, 10 s later (30 s for the learner), SIGKILL:
    # every service ends on the SIGTERM alone. uvicorn (0.29 and later) shuts the
    # gateway down and then re-raises the signal, so the api ends "by SIGTERM"
    # (exit 143 in Docker), not by the SIGKILL that a hung shutdown would get.
    codes = {child.name: child.stop(timeout_s=10) for child in reversed(group.children)}
    assert codes.pop("api") in (0, -signal.SIGTERM)
    assert codes == {"learner": 0, "robot_sim": 0, "router": 0}


def _wait_for_run(client, run_id, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = client.get(f"/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return run
        time.sleep(0.2)
    raise TimeoutError(f"run {run_id} still {run['status']} after {timeout_s} s")


def _wait_until(check, timeout_s, message):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if check():
            return
        time.sleep(0.3)
    raise TimeoutError(message)
