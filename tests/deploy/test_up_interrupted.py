"""An interrupted `tendril up`: its run is marked interrupted, and the next `up` cancels it or resumes it alone."""

import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from tendril.processes import free_port


def up(data: Path, *args: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "tendril", "up", "--insecure", "--robots", "1", "--executions", "1",
            "--data", str(data), "--port", str(free_port()), "--router-port", str(free_port()), *args]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def runs(data: Path) -> list[tuple[str, str]]:
    with sqlite3.connect(data / "registry.db") as db:
        return db.execute("SELECT id, status FROM runs ORDER BY rowid").fetchall()


def interrupt_while_training(data: Path, iterations: int) -> str:
    proc = up(data, "--iterations", str(iterations))
    deadline = time.monotonic() + 180
    while not list((data / "runs").glob("*/job.json")):  # the learner has taken the run
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.3)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    [(run_id, status)] = runs(data)
    assert status == "interrupted"  # not "running" forever
    return run_id


def test_the_next_up_cancels_the_interrupted_run_and_says_so(tmp_path):
    data = tmp_path / "data"
    old = interrupt_while_training(data, 200_000)
    proc = up(data, "--iterations", "30", "--exit-after-train")
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, out + err
    assert f"run {old} of an earlier `tendril up` was interrupted at" in err and "cancelled it" in err
    assert runs(data)[0] == (old, "cancelled") and runs(data)[1][1] == "succeeded"
    learner_log = (data / "logs" / "learner.log").read_text()
    assert f"not resuming run {old}: the gateway has it cancelled" in learner_log
    assert f"resuming run {old} after a restart" not in learner_log.split("not resuming")[-1]


def test_up_resume_continues_the_interrupted_run_alone(tmp_path):
    data = tmp_path / "data"
    old = interrupt_while_training(data, 4000)
    proc = up(data, "--iterations", "4000", "--exit-after-train", "--resume")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, out + err
    assert f"resuming run {old}, which an earlier `tendril up` left interrupted" in err
    assert runs(data) == [(old, "succeeded")]  # no second run was started
