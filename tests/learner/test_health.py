"""`tendril health`: 0 when the service answers, 1 with the reason when it does not."""

import os
import subprocess

from tendril.processes import free_port, tendril_command


def health(what, **env):
    return subprocess.run(tendril_command("health", what, "--timeout", "2"), capture_output=True, text=True,
                          timeout=60, env={**os.environ, **env})


def test_sim_health_asks_each_robot(endpoint):
    ok = health("sim", TENDRIL_ROUTER_ENDPOINT=endpoint, TENDRIL_ROBOTS="clear-1,clear-2")
    assert ok.returncode == 0, ok.stderr
    missing = health("sim", TENDRIL_ROUTER_ENDPOINT=endpoint, TENDRIL_ROBOTS="clear-1,nobody")
    assert missing.returncode == 1 and "robot nobody does not answer" in missing.stderr


def test_learner_and_api_health_without_them(endpoint):
    learner = health("learner", TENDRIL_ROUTER_ENDPOINT=endpoint, TENDRIL_LEARNER_ID="absent-learner")
    assert learner.returncode == 1 and "learner absent-learner does not answer" in learner.stderr
    api = health("api", TENDRIL_API_PORT=str(free_port()))
    assert api.returncode == 1 and "no gateway on port" in api.stderr
