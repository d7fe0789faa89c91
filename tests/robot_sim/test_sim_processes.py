"""`tendril router` and `tendril sim` as separate processes, driven by examples/plain_client.py."""

import json
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import pytest

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "plain_client.py"


class Process:
    """A child process whose stdout lines are collected by a thread as they come."""

    def __init__(self, *args: str, env: dict | None = None):
        self.popen = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})}
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_for_lines(self, marker: str, count: int = 1, timeout_s: float = 60.0) -> list[str]:
        found = []
        while len(found) < count:
            try:
                line = self.lines.get(timeout=timeout_s)
            except queue.Empty:
                self.popen.kill()
                pytest.fail(f"no {marker!r} line in {timeout_s} s; stderr: {self.popen.stderr.read()}")
            if marker in line:
                found.append(line)
        return found

    def stop(self, signum: int) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signum)
        try:
            return self.popen.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise


@pytest.fixture(scope="module")
def services(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Process(str(BIN / "tendril"), "router", "--listen", endpoint)
    router.wait_for_lines("tendril router ready")
    sim = Process(str(BIN / "tendril"), "sim", "--robot", "r1", "--robot", "r2", "--connect", endpoint, "--seed", "3")
    ready = sim.wait_for_lines("tendril sim ready", count=2)
    yield endpoint, router, sim, ready
    for process in (sim, router):
        if process.popen.poll() is None:
            process.stop(signal.SIGKILL)


def test_sim_prints_one_ready_line_per_robot(services):
    _, _, _, ready = services
    assert [line.split()[4] for line in ready] == ["r1", "r2"]
    assert all("scenario planar, 15 states, 6 actions, link none" in line for line in ready)


def test_plain_client_example(services):
    endpoint = services[0]
    done = subprocess.run(
        [sys.executable, str(EXAMPLE), "--connect", endpoint, "--robot", "r2", "--actions", "5,5,5,1,0,0"],
        capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("info robot=r2 scenario=planar states=15 actions=6 link=none version=")
    assert lines[1].startswith("reset to=7 state=7 valid=true image=64x64x3")
    # right, right, right (distal limit), stay, up, up (proximal limit)
    expected = ["state=8 valid=true", "state=9 valid=true", "state=9 valid=false reason=limit",
                "state=9 valid=true", "state=4 valid=true", "state=4 valid=false reason=limit"]
    steps = lines[2:]
    assert len(steps) == len(expected)
    for line, outcome in zip(steps, expected, strict=True):
        assert outcome in line and "image=64x64x3" in line, line


def test_services_stop_cleanly_on_signals(services):
    _, router, sim, _ = services
    assert sim.stop(signal.SIGINT) == 0
    assert router.stop(signal.SIGTERM) == 0
    for process in (sim, router):
        assert "Traceback" not in process.popen.stderr.read()


def test_snapshot_writes_features_and_mosaic(tmp_path):
    """A two-state scenario from a file keeps the rendering short."""
    scenario = {
        "name": "tiny",
        "robot": {"sections": [{"name": "only", "length_m": 0.5, "bending_deg": [0, 90]}]},
        "camera": {"width": 16, "height": 16},
        "goal": {"position_m": [0.5, 0.0, 0.5]},
    }
    (tmp_path / "tiny.json").write_text(json.dumps(scenario))
    out = tmp_path / "snap"
    command = [str(BIN / "tendril"), "snapshot", "--scenario", str(tmp_path / "tiny.json"), "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "snapshot of tiny: 2 states" in done.stdout
    features = json.loads((out / "features.json").read_text())
    assert features["states"] == ["S1", "S2"] and len(features["S_obj"]) == 2
    assert cv2.imread(str(out / "mosaic.png")) is not None


@pytest.mark.parametrize(
    ("args", "env", "message"),
    [
        (["sim", "--loss", "2"], {}, "loss"),
        (["sim", "--link-profile", "mars"], {}, "unknown link profile 'mars'"),
        (["sim", "--robot", "a/b"], {}, "robot id"),
        (["sim", "--scenario", "nowhere"], {}, "no scenario 'nowhere'"),
        (["sim", "--seed", "lucky"], {}, "Invalid value for '--seed'"),
        (["sim"], {"TENDRIL_DELAY_MS": "-5"}, "delay_ms"),
        (["router", "--listen", "nowhere"], {}, "endpoint 'nowhere'"),
        (["snapshot", "--scenario", "planar"], {}, "--out"),
    ],
)
def test_bad_flags_exit_2_with_a_message_and_no_traceback(free_port, args, env, message):
    args = [a.format(port=free_port()) for a in args]
    done = subprocess.run([str(BIN / "tendril"), *args], capture_output=True, text=True, timeout=30,
                          env={**os.environ, **env})
    assert done.returncode == 2, done.stderr
    assert message in done.stderr
    assert "Traceback" not in done.stderr


def test_a_router_that_is_not_there_exits_3_with_a_message_and_no_traceback(free_port):
    done = subprocess.run([str(BIN / "tendril"), "sim", "--connect", f"tcp/127.0.0.1:{free_port()}"],
                          capture_output=True, text=True, timeout=30, env={**os.environ, "TENDRIL_CONNECT_TIMEOUT_S": "0.2"})
    assert done.returncode == 3, done.stderr
    assert "cannot connect" in done.stderr and "Traceback" not in done.stderr
