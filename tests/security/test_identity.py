"""A robot or learner started with another identity's certificate is refused at start, in one line."""

import os
import subprocess
import sys

import pytest

from tendril.processes import free_port
from tendril.secure_plane import SecurePlane


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    plane = SecurePlane(tmp_path_factory.mktemp("pki"), f"tls/127.0.0.1:{free_port()}", ("tendril-1",), "learner-1")
    plane.prepare()
    return plane


def tendril(*args, env=None):
    return subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "300", **(env or {})})


@pytest.mark.parametrize("command, env, message", [
    (["sim", "--robot", "tendril-2"], {}, "robot:tendril-1, which cannot serve robot tendril-2"),
    (["learner"], {"TENDRIL_LEARNER_ID": "learner-2"}, "learner:learner-1, which cannot serve learner learner-2"),
])
def test_another_identitys_certificate_is_refused_before_connecting(plane, command, env, message):
    role, name = ("robot", "tendril-1") if command[0] == "sim" else ("learner", "learner-1")
    done = tendril(*command, "--zenoh-config", str(plane.config(role, name)), env=env)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr
