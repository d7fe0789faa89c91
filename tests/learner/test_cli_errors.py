"""Failures a user can cause end in one line and an exit code of their own, never a traceback:
2 bad input, 3 something that does not answer, 4 an output that cannot be written."""

import json
import os
import subprocess
import sys
import time

from tendril.processes import free_port

FAST = ["--iterations", "30", "--executions", "1"]


def tendril(*args: str, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def one_line_error(done: subprocess.CompletedProcess, code: int, text: str) -> None:
    assert done.returncode == code, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout, done.stderr
    assert text in " ".join(done.stderr.split()), done.stderr


def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    started = time.monotonic()
    # no router runs on this port: the check must come before any connection is tried
    dead = f"tcp/127.0.0.1:{free_port()}"
    one_line_error(tendril("train", "--out", str(blocker / "policy.json"), "--connect", dead, *FAST), 4,
                   f"--out's folder {blocker} is not a folder")
    one_line_error(tendril("train", "--out", str(tmp_path), "--connect", dead, *FAST), 4,
                   f"--out {tmp_path} is a folder; give the file's name")
    one_line_error(tendril("snapshot", "--scenario", "planar", "--out", str(blocker / "snap")), 4,
                   f"--out {blocker / 'snap'} is not a folder")
    one_line_error(tendril("experiment", "spatial", "--out", str(blocker)), 4, f"--out {blocker} is not a folder")
    assert time.monotonic() - started < 60  # no experiment, render or training ran


def test_a_robot_that_does_not_answer_is_one_line(endpoint):
    one_line_error(tendril("deploy", "--policy", "1", "--robot", "tendril-9", "--connect", endpoint), 3,
                   "robot 'tendril-9' does not answer")


def test_a_gateway_whose_router_is_gone_says_so_and_does_not_start(tmp_path):
    dead = f"tcp/127.0.0.1:{free_port()}"
    done = tendril("api", "--connect", dead, "--port", str(free_port()), env={"TENDRIL_DB": str(tmp_path / "r.db")})
    one_line_error(done, 3, "the gateway cannot reach its Zenoh router")


def test_train_names_its_run_and_the_same_run_writes_the_policy_again_without_training(endpoint, tmp_path):
    first, again = tmp_path / "a.json", tmp_path / "b.json"
    common = ["--robot", "clear-1", "--connect", endpoint, "--run", "named-run", "--runs-dir", str(tmp_path / "runs"),
              "--iterations", "200", "--seed", "4"]
    done = tendril("train", "--out", str(first), *common)
    assert done.returncode == 0, done.stderr
    assert "run named-run" in done.stderr
    started = time.monotonic()
    done = tendril("train", "--out", str(again), *common)
    assert done.returncode == 0, done.stderr
    assert json.loads(first.read_text())["theta"] == json.loads(again.read_text())["theta"]
    assert time.monotonic() - started < 30
