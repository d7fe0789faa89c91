"""A step's round trip over mTLS with access control against plain tcp, side by side in one run.

Two planes run at once on loopback: a plain `tcp/` router with its robot
service, and a `tls/` router with mutual authentication and the generated
access control with its own robot service, each robot under its own
certificate. One learner-side process steps both robots in alternating blocks,
so that both see the same machine load, and reports p50/p99 of each and the
difference. Goal: TLS adds at most 0.3 ms at p50.

    .venv/bin/python bench/bench_tls_roundtrip.py [--steps 2000] [--block 50]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tendril.link import favour_latency
from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.robot_client import RobotClient
from tendril.secure_plane import SecurePlane
from tendril.zenoh_config import open_session

STRAIGHT, LEFT, RIGHT = 7, 3, 5
ROBOT = "bench-1"


def timed_steps(client: RobotClient, count: int) -> list[float]:
    """ms from sending each (moving) step to holding its decoded image."""
    times = []
    for k in range(count):
        start_s = time.perf_counter()
        client.step((RIGHT, LEFT)[k % 2]).image()
        times.append((time.perf_counter() - start_s) * 1000)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per plane")
    parser.add_argument("--block", type=int, default=50, help="steps per plane before switching")
    args = parser.parse_args()
    favour_latency()
    with tempfile.TemporaryDirectory() as tmp, ProcessGroup(Path(tmp) / "logs") as group:
        tcp = f"tcp/127.0.0.1:{free_port()}"
        plane = SecurePlane(Path(tmp) / "pki", f"tls/127.0.0.1:{free_port()}", (ROBOT,), "bench-learner")
        plane.prepare()
        start_router(group, tcp)
        start_sim(group, tcp, [ROBOT], name="sim-tcp")
        start_router(group, plane.endpoint, env={"TENDRIL_ZENOH_CONFIG": str(plane.config("router", "router"))})
        start_sim(group, plane.endpoint, [ROBOT], name="sim-tls",
                  env={"TENDRIL_ZENOH_CONFIG": str(plane.config("robot", ROBOT))})
        sessions = {"tcp": open_session("client", connect=[tcp]),
                    "mTLS+ACL": open_session("client", config_file=plane.config("learner", "bench-learner"))}
        clients = {name: RobotClient(session, ROBOT) for name, session in sessions.items()}
        times: dict[str, list[float]] = {name: [] for name in clients}
        try:
            for client in clients.values():
                client.reset(STRAIGHT)
                timed_steps(client, 20)  # warm up: every picture rendered once
            while len(times["tcp"]) < args.steps:
                for name, client in clients.items():
                    times[name] += timed_steps(client, args.block)
        finally:
            for name, client in clients.items():
                client.close()
                sessions[name].close()
    p = {name: np.percentile(ms, [50, 99]) for name, ms in times.items()}
    for name, (p50, p99) in p.items():
        print(f"{name:9s} step round trip: p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  (n={len(times[name])})")
    added = p["mTLS+ACL"] - p["tcp"]
    verdict = "within" if added[0] <= 0.3 else "OVER"
    print(f"TLS adds p50 {added[0]:+.3f} ms, p99 {added[1]:+.3f} ms ({verdict} the 0.3 ms goal at p50)")


if __name__ == "__main__":
    main()
