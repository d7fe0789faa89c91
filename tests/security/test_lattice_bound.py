"""A scenario whose lattice is beyond the bound is refused at once, wherever it arrives.

The attack: four sections of two DoFs with 7 values each, 7^8 = 5 764 801 states
in 1.5 KB of JSON, made `tendril snapshot`, the learner and the gateway allocate
gigabytes or work for minutes. Each door is tried here as it is used (the CLI as
a subprocess, the learner as its own process over Zenoh, the gateway's POST
/policies) and must refuse in under a second and under 100 MB of extra memory,
measured in the process under test.
"""

import json
import os
import subprocess
import sys
import time
from importlib import resources

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tendril.api.app import create_app
from tendril.api.settings import ApiSettings
from tendril.core.features import FeatureMemory
from tendril.errors import InputError
from tendril.files import MAX_SCENARIO_FILE_BYTES, load_builtin_scenario, load_scenario
from tendril.policy_file import Provenance, build_policy_file
from tendril.processes import ProcessGroup, free_port, start_router, tendril_command
from tendril.wire import LEARNER_JOBS_KEY
from tendril.zenoh_config import open_session

MAX_SECONDS = 1.0
MAX_EXTRA_KB = 100 * 1024
HUGE_STATES = "5764801 states (7 x 7 x 7 x 7 x 7 x 7 x 7 x 7); at most 100000 are allowed"
TOKEN = "bound-test-token"


def huge_scenario() -> dict:
    """spatial.json with four sections, each of 7 bending angles and 7 bending planes."""
    data = json.loads(resources.files("tendril.scenarios").joinpath("spatial.json").read_text())
    angles = [-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0]
    planes = [0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0]
    sections = [{"name": f"s{i}", "length_m": 0.25, "bending_deg": angles, "phi_deg": planes} for i in range(4)]
    return {**data, "name": "huge", "robot": {**data["robot"], "sections": sections}}


def proc_status_kb(pid: int | str, field: str) -> int:
    """A memory figure of a process from /proc/<pid>/status, in kB (VmRSS now, VmHWM its peak)."""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise LookupError(f"/proc/{pid}/status has no {field}")


def reset_peak_rss(pid: int | str) -> int:
    """Reset a process's peak RSS to its RSS now (Linux clear_refs 5); returns that RSS in kB."""
    with open(f"/proc/{pid}/clear_refs", "w") as file:
        file.write("5")
    return proc_status_kb(pid, "VmRSS")


# Runs a command as its grandchild and prints its exit code and peak RSS. A child of this
# test would report the test process's own RSS as its peak: Linux carries the parent's
# high-water mark over fork and exec. A small launcher in between carries only its own.
LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    os.execv(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def run_measured(argv: list[str], cwd, env: dict[str, str]) -> tuple[int, str, float, int]:
    """(exit code, stderr, seconds, peak RSS in kB) of a command, its peak from its own rusage (wait4)."""
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-S", "-c", LAUNCHER, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, check=True)
    seconds = time.monotonic() - start
    code, peak_kb = map(int, done.stdout.split())
    return code, done.stderr, seconds, peak_kb


@pytest.mark.parametrize("scenario, message", [
    ("huge.json", f"scenario file huge.json is invalid: robot: the lattice would have {HUGE_STATES}"),
    ("/dev/zero", "scenario file /dev/zero is not a regular file"),
])
def test_snapshot_refuses_at_once_in_one_line(tmp_path, scenario, message):
    (tmp_path / "huge.json").write_text(json.dumps(huge_scenario()))
    # rich wraps at 80 columns when stderr is no terminal; a terminal this wide shows the line whole
    env = {**os.environ, "COLUMNS": "400"}
    argv = tendril_command("snapshot", "--scenario", scenario, "--out", "out")
    # the same command refused before any scenario is read: the interpreter's own start-up cost
    base_code, _, base_s, base_kb = run_measured(tendril_command("snapshot", "--scenario", "absent.json",
                                                                 "--out", "out"), tmp_path, env)
    code, stderr, seconds, peak_kb = run_measured(argv, tmp_path, env)
    print(f"\nsnapshot {scenario}: {seconds:.2f} s, peak RSS {peak_kb / 1024:.0f} MB; "
          f"start-up alone {base_s:.2f} s, {base_kb / 1024:.0f} MB")
    assert base_code == 2 and code == 2
    assert stderr.strip().splitlines() == [f"error: {message}"]
    assert seconds - base_s < MAX_SECONDS and peak_kb - base_kb < MAX_EXTRA_KB
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def learner(tmp_path_factory):
    """A router and a learner, each its own process; the learner's pid and a session to reach it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    runs = tmp_path_factory.mktemp("runs")
    with ProcessGroup(tmp_path_factory.mktemp("logs")) as group:
        start_router(group, endpoint)
        child = group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(runs)),
                            env={"TENDRIL_LEARNER_ID": "bound-learner"}, ready="tendril learner ready")
        session = open_session("client", connect=[endpoint])
        yield child.proc.pid, session, runs
        session.close()


def test_a_learner_refuses_a_job_carrying_the_huge_scenario(learner):
    pid, session, runs = learner
    job = json.dumps({"run_id": "huge-1", "scenario": huge_scenario(), "robots": ["r1"], "iterations": 10}).encode()
    list(session.get(LEARNER_JOBS_KEY, payload=b"{}", timeout=5.0))  # warm: the query path itself is not measured
    before_kb = reset_peak_rss(pid)
    start = time.monotonic()
    replies = list(session.get(LEARNER_JOBS_KEY, payload=job, timeout=5.0))
    seconds = time.monotonic() - start
    extra_kb = proc_status_kb(pid, "VmHWM") - before_kb
    print(f"\nlearner: refused in {seconds * 1000:.0f} ms, peak RSS +{extra_kb / 1024:.1f} MB")
    assert len(replies) == 1 and replies[0].err is not None
    error = json.loads(replies[0].err.payload.to_bytes())["error"]
    assert error.startswith("bad training job: scenario.object.robot:") and HUGE_STATES in error
    assert seconds < MAX_SECONDS and extra_kb < MAX_EXTRA_KB
    assert not (runs / "huge-1").exists()


def planar_policy_body(scenario: dict) -> bytes:
    """A real planar policy file (as a learner uploads it) with its scenario replaced by ``scenario``."""
    planar = load_builtin_scenario("planar")
    lattice = planar.lattice()
    provenance = Provenance(run_id="bound", seed=0, alpha=0.1, beta=0.3, gamma=0.95, iterations=0, robot=["t1"])
    policy = build_policy_file(planar, np.zeros((1, 3)), np.zeros((1, 3)), [FeatureMemory.empty(lattice)], [0], [0],
                               None, provenance)
    return json.dumps({**json.loads(policy.model_dump_json()), "scenario": scenario}).encode()


def test_the_gateway_refuses_a_policy_with_the_huge_scenario(tmp_path):
    settings = ApiSettings(db=tmp_path / "registry.db", api_token=TOKEN)
    headers = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
    planar = json.loads(load_builtin_scenario("planar").model_dump_json())
    with TestClient(create_app(settings)) as client:
        # the same file with its own scenario is stored: the lattice, nothing else, is what is refused
        assert client.post("/policies", content=planar_policy_body(planar), headers=headers).status_code == 201
        body = planar_policy_body(huge_scenario())
        before_kb = reset_peak_rss("self")
        start = time.monotonic()
        reply = client.post("/policies", content=body, headers=headers)
        seconds = time.monotonic() - start
        extra_kb = proc_status_kb("self", "VmHWM") - before_kb
        print(f"\ngateway: 422 in {seconds * 1000:.0f} ms, peak RSS +{extra_kb / 1024:.1f} MB")
        assert reply.status_code == 422
        assert any(HUGE_STATES in line for line in reply.json()["errors"]), reply.json()
        assert seconds < MAX_SECONDS and extra_kb < MAX_EXTRA_KB
        assert len(client.get("/policies").json()["policies"]) == 1


def test_the_cli_reads_only_regular_files_of_bounded_size(tmp_path):
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)  # opening it to read would block until a writer comes: a refusal must not open it
    big = tmp_path / "big.json"
    big.write_text(" " * MAX_SCENARIO_FILE_BYTES + "{}")
    (tmp_path / "extends-zero.json").write_text(json.dumps({"extends": "/dev/zero"}))
    cases = [("/dev/zero", "is not a regular file"), (str(fifo), "is not a regular file"),
             (str(tmp_path), "is not a regular file"),
             (str(big), f"has {MAX_SCENARIO_FILE_BYTES + 2} bytes; at most {MAX_SCENARIO_FILE_BYTES} are read"),
             (str(tmp_path / "extends-zero.json"), "scenario file /dev/zero is not a regular file")]
    for path, message in cases:
        start = time.monotonic()
        with pytest.raises(InputError, match=message):
            load_scenario(path)
        assert time.monotonic() - start < MAX_SECONDS
