"""Every command that starts processes stops them all on SIGINT and SIGTERM.

Each case runs the real command with a marker in its environment (children
inherit it), waits until the processes it starts are up, signals it, and then
looks through /proc for anything still carrying the marker.
"""

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

COMMANDS = {
    "planar": ["experiment", "planar", "--iterations", "100000", "--robots", "2", "--runs-per-state", "1"],
    "spatial": ["experiment", "spatial", "--iterations", "100000", "--runs", "2"],
    "sweep-alpha": ["experiment", "sweep-alpha", "--iterations", "100000", "--samples", "2"],
    "sweep-beta": ["experiment", "sweep-beta", "--iterations", "100000", "--samples", "2"],
    "obstacles": ["experiment", "obstacles", "--runs", "2", "--scenario", "planar-virtual"],
    "reuse": ["experiment", "reuse", "--episodes", "2"],
}


def marked(marker: str) -> list[int]:
    """PIDs of live processes whose environment carries ``marker``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            state = (entry / "stat").read_text().split(") ")[-1][0]
        except OSError:
            continue
        if marker.encode() in environ and state != "Z":
            found.append(int(entry.name))
    return found


def start(args: list[str], tmp_path: Path, marker: str) -> subprocess.Popen:
    env = {**os.environ, "TENDRIL_TEST_MARK": marker}
    return subprocess.Popen([sys.executable, "-m", "tendril", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_children(proc: subprocess.Popen, marker: str, count: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if len(marked(marker)) >= count + 1:  # the command itself and its children
            time.sleep(1.0)  # let them get to work
            return
        time.sleep(0.2)
    raise AssertionError(f"fewer than {count} children came up")


def stop_and_check(proc: subprocess.Popen, marker: str, signum: int) -> str:
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    deadline = time.monotonic() + 10
    while marked(marker) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = marked(marker)
    for pid in left:  # leave nothing behind for the next test, whatever this one finds
        os.kill(pid, signal.SIGKILL)
    assert not left, f"left running: {left}"
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err, err
    return err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("name", list(COMMANDS))
def test_a_signal_stops_the_command_and_everything_it_started(tmp_path, name, signum):
    marker = uuid.uuid4().hex
    proc = start([*COMMANDS[name], "--out", str(tmp_path / "out")], tmp_path, marker)
    wait_for_children(proc, marker, count=2)  # a router and a robot service
    err = stop_and_check(proc, marker, signum)
    assert f"interrupted ({signal.Signals(signum).name}): stopped" in err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_up_trains_stops_every_service(tmp_path, signum):
    from tendril.processes import free_port

    marker = uuid.uuid4().hex
    proc = start(["up", "--insecure", "--iterations", "100000", "--robots", "1", "--executions", "1",
                  "--data", str(tmp_path / "data"), "--port", str(free_port()), "--router-port", str(free_port())],
                 tmp_path, marker)
    wait_for_children(proc, marker, count=4)  # router, robot, gateway, learner
    runs = tmp_path / "data" / "runs"
    deadline = time.monotonic() + 120
    while not (runs.is_dir() and any(runs.iterdir())):  # the learner has taken the run
        assert time.monotonic() < deadline and proc.poll() is None, "the run never started"
        time.sleep(0.5)
    stop_and_check(proc, marker, signum)
