"""Benchmark: GET of one stored policy from the API gateway under load, from other processes.

    .venv/bin/python bench/bench_api.py [--seconds 10] [--clients 2] [--path detail|download]

Starts `tendril api` (one uvicorn worker) on a free 127.0.0.1 port over a fresh
database, uploads one Table I policy (1500 iterations, 15 executions), then runs
--clients processes, each a keep-alive httpx client requesting the policy back to
back for --seconds. Prints requests/s and the latency percentiles over all requests.
Goal on the 2-core reference machine: >= 1000 requests/s with p99 <= 25 ms. The server's CPU
time per request is printed too: unlike requests/s it does not depend on other load.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.features import FeatureMemory
from tendril.core.vectorized import train_vectorized
from tendril.files import load_feature_table, load_scenario
from tendril.policy_file import Provenance, build_policy_file

FEATURES = Path(__file__).parents[1] / "scenarios" / "features" / "planar-paper.json"
TOKEN = "bench-token"
PATHS = {"detail": "/policies/{id}", "download": "/policies/{id}/download"}


def table_i_policy() -> str:
    scenario = load_scenario("planar")
    lattice = scenario.lattice()
    env = FeatureTableEnv(lattice, load_feature_table(FEATURES))
    starts = list(range(lattice.n_states))
    res = train_vectorized(lattice, env, scenario.learning, 0, starts, iterations=1500)
    memories = [FeatureMemory(res.memory.seen[i], res.memory.i_avg[i], res.memory.s_obj[i], res.memory.blocked[i])
                for i in range(len(starts))]
    provenance = Provenance(run_id="bench", seed=0, alpha=0.1, beta=0.3, gamma=0.95, iterations=1500,
                            executions=len(starts), robot=["tendril-1"])
    return build_policy_file(scenario, res.theta, res.w, memories, starts, res.states.tolist(),
                             res.theta_history.mean(axis=1), provenance).model_dump_json()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_gateway(db: Path, port: int) -> subprocess.Popen:
    env = {**os.environ, "TENDRIL_DB": str(db), "TENDRIL_API_TOKEN": TOKEN}
    server = subprocess.Popen([str(Path(sys.executable).parent / "tendril"), "api", "--port", str(port)], env=env)
    for _ in range(300):
        try:
            httpx.get(f"http://127.0.0.1:{port}/health", timeout=1.0)
            return server
        except httpx.TransportError:
            time.sleep(0.05)
    server.kill()
    raise SystemExit("tendril api did not come up")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def hammer(url: str, seconds: float) -> tuple[list[float], int]:
    """Request url back to back for `seconds`; the latency of each request, and the count of failures."""
    latencies, failures = [], 0
    with httpx.Client(timeout=5.0) as client:
        client.get(url)  # connect before the clock starts
        deadline = time.perf_counter() + seconds
        while (start := time.perf_counter()) < deadline:
            reply = client.get(url)
            latencies.append(time.perf_counter() - start)
            failures += reply.status_code != 200
    return latencies, failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--clients", type=int, default=2, help="client processes, one connection each")
    parser.add_argument("--path", choices=PATHS, default="detail", help="GET /policies/{id} or its /download")
    args = parser.parse_args()

    body = table_i_policy()
    with tempfile.TemporaryDirectory() as tmp:
        port = free_port()
        server = start_gateway(Path(tmp) / "registry.db", port)
        try:
            base = f"http://127.0.0.1:{port}"
            created = httpx.post(f"{base}/policies", content=body, headers={
                "Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}).json()
            url = base + PATHS[args.path].format(id=created["id"])
            size = len(httpx.get(url).content)
            with multiprocessing.get_context("spawn").Pool(args.clients) as pool:
                cpu_before = cpu_seconds(server.pid)
                results = pool.starmap(hammer, [(url, args.seconds)] * args.clients)
                server_cpu = cpu_seconds(server.pid) - cpu_before
        finally:
            server.terminate()
            server.wait(timeout=15)
    latencies = np.concatenate([np.asarray(lat) for lat, _ in results]) * 1000.0
    failures = sum(f for _, f in results)
    print(f"GET {PATHS[args.path]} ({size} bytes), {args.clients} client processes, {args.seconds:g} s, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"requests: {len(latencies)}  failed: {failures}  requests/s: {len(latencies) / args.seconds:.0f}")
    print("latency ms: p50 {:.2f}  p90 {:.2f}  p99 {:.2f}  max {:.2f}".format(
        *np.percentile(latencies, [50, 90, 99]), latencies.max()))
    # CPU per request does not depend on what else the machine runs; requests/s does
    per_request = server_cpu / len(latencies) * 1000.0
    print(f"server CPU per request: {per_request:.3f} ms (one core's worth: {1000 / per_request:.0f} requests/s)")


if __name__ == "__main__":
    main()
