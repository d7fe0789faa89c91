"""`tendril up`: the whole system as separate processes, end to end, and nothing left behind."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from tendril.processes import free_port


def up_command(data: Path, *extra: str) -> tuple[list[str], int]:
    port = free_port()
    return [sys.executable, "-m", "tendril", "up", "--router-port", str(free_port()), "--port", str(port),
            "--data", str(data), *extra], port


def processes_mentioning(text: str) -> list[int]:
    """PIDs of live processes whose command line contains ``text`` (orphans, after the parent is gone)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def run_policy(data: Path) -> dict:
    (path,) = data.glob("runs/*/policy.json")
    return json.loads(path.read_text())


def test_up_trains_prints_the_policy_from_rest_and_exits_cleanly(tmp_path):
    argv, _ = up_command(tmp_path, "--exit-after-train", "--iterations", "300")
    done = subprocess.run(argv, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "fetched over REST" in done.stdout and "mean absolute difference" in done.stdout
    assert "/ui/policies/1" in done.stdout
    assert processes_mentioning(str(tmp_path)) == []


def test_up_serves_until_ctrl_c_and_the_policy_is_fetched_by_alias(tmp_path):
    argv, port = up_command(tmp_path, "--iterations", "200")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if "press Ctrl-C" in line or proc.poll() is not None:
            break
    assert proc.poll() is None, "".join(lines)
    policy = httpx.get(f"http://127.0.0.1:{port}/deployments/planar/latest", timeout=10).json()
    assert policy["format"] == "tendril.policy/1" and len(policy["theta"]) == 3
    # the write token is where up says it is, for the owner only, and it opens REST writes
    token_file = tmp_path / "api-token"
    assert f"write token for the REST API: in {token_file}" in " ".join("".join(lines).split())
    assert token_file.stat().st_mode & 0o777 == 0o600
    bearer = {"Authorization": f"Bearer {token_file.read_text().strip()}"}
    tagged = httpx.post(f"http://127.0.0.1:{port}/policies/1/tags", json={"tags": ["first"]}, headers=bearer, timeout=10)
    refused = httpx.post(f"http://127.0.0.1:{port}/policies/1/tags", json={"tags": ["x"]}, timeout=10)
    assert tagged.status_code < 300 and refused.status_code == 401, (tagged.text, refused.text)
    assert processes_mentioning(str(tmp_path))  # the services are up
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 0
    assert processes_mentioning(str(tmp_path)) == []


def test_a_slow_lossy_link_gives_the_same_policy(tmp_path):
    results = {}
    for profile in ("none", "gateway-fast"):
        data = tmp_path / profile
        argv, _ = up_command(data, "--exit-after-train", "--iterations", "100", "--executions", "2",
                             "--link-profile", profile, "--seed", "7")
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
        results[profile] = run_policy(data)
    assert results["gateway-fast"]["theta"] == results["none"]["theta"]
    assert results["gateway-fast"]["w"] == results["none"]["w"]


def test_a_long_link_is_announced_with_the_runs_expected_duration():
    from tendril.link import LINK_PROFILES
    from tendril.up import expected_run_s

    # the gateway link's 1.3 s one way: 1500 iterations of 2 executions per robot wait 2 x 1500 round trips
    assert expected_run_s(LINK_PROFILES["gateway"], 1500, 4, 2) == 1500 * 2 * 2 * 1.3
    assert expected_run_s(LINK_PROFILES["none"], 1500, 4, 2) == 0.0
