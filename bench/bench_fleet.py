"""Benchmark: runs per minute and steps per second of a fleet, 1, 2 and 4 learners x 4, 8 and 16 robots.

    .venv/bin/python bench/bench_fleet.py [--iterations 300] [--runs-per-robot 2] [--learners 1 2 4]
                                          [--robots 4 8 16]

Everything as separate processes on this machine, plain tcp (no TLS, so that all robots live in one
robot process: under access control each robot needs a process of its own): one router, one
`tendril sim` serving the largest number of robots, one gateway (`tendril api`, SQLite) per learner
count, and the learners. Each cell posts ``runs-per-robot x robots`` runs of one execution of
``iterations`` iterations, each naming one robot (round robin), so at most one run a robot holds it
at a time (the leases) and the gateway spreads them over the learners (least loaded). The cell's
time runs from the first POST to the last run's end. For the largest cell it also counts every
message the router carries on ``tendril/**`` (a subscriber of its own, which the router serves as
well), and for every cell the CPU seconds each kind of process spent, per step: what the
paper-estimate of a second machine in docs/benchmarks.md is made from.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import httpx

from tendril.processes import ProcessGroup, free_port, start_api, start_learner, start_router, start_sim
from tendril.zenoh_config import open_session

TOKEN = "bench-fleet-token"
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


class Counter:
    def __init__(self, session):
        self.count, self.bytes = 0, 0
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber("tendril/**", self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self.count += 1
            self.bytes += len(sample.payload)

    def close(self) -> None:
        self._sub.undeclare()


def run_cell(client: httpx.Client, robots: list[str], runs_per_robot: int, iterations: int) -> tuple[float, int]:
    """Post the cell's runs, wait for all to end; (wall seconds, runs that succeeded)."""
    started = time.perf_counter()
    ids = [client.post("/runs", json={"scenario": "planar", "robots": [robots[k % len(robots)]],
                                      "iterations": iterations, "seed": k}).json()["id"]
           for k in range(runs_per_robot * len(robots))]
    pending, succeeded = set(ids), 0
    while pending:  # one list a poll, not a GET a run: the gateway's CPU is part of what is measured
        for run in client.get("/runs", params={"limit": 1000}).json()["runs"]:
            if run["id"] in pending and run["status"] in ("succeeded", "failed", "cancelled"):
                pending.discard(run["id"])
                succeeded += run["status"] == "succeeded"
        time.sleep(0.1)
    return time.perf_counter() - started, succeeded


def fleet(tmp: Path, endpoint: str, group: ProcessGroup, robot_ids: list[str], args, counter_session) -> list[dict]:
    rows = []
    for n_learners in args.learners:
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        api = start_api(group, endpoint, port, name=f"api-{n_learners}",
                        env={"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp / f"registry-{n_learners}.db")})
        client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)
        while True:
            try:
                if client.get("/health").status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        learners = [start_learner(group, endpoint, tmp / f"runs-{n_learners}-{i}", api_url=url,
                                  name=f"learner-{n_learners}-{i}", env={"TENDRIL_LEARNER_ID": f"bench-{i}",
                                                                          "TENDRIL_API_TOKEN": TOKEN})
                    for i in range(n_learners)]
        run_cell(client, robot_ids[:n_learners], 1, 20)  # warm-up: every learner has imported and run once
        for n_robots in args.robots:
            pids = {"router": group.children[0].proc.pid, "sim": group.children[1].proc.pid, "api": api.proc.pid,
                    "learners": [c.proc.pid for c in learners]}
            before = {k: sum(cpu_s(p) for p in (v if isinstance(v, list) else [v])) for k, v in pids.items()}
            largest = n_learners == max(args.learners) and n_robots == max(args.robots)
            counter = Counter(counter_session) if largest else None
            wall, ok = run_cell(client, robot_ids[:n_robots], args.runs_per_robot, args.iterations)
            if counter is not None:
                counter.close()
            after = {k: sum(cpu_s(p) for p in (v if isinstance(v, list) else [v])) for k, v in pids.items()}
            steps = ok * args.iterations
            row = {"learners": n_learners, "robots": n_robots, "runs": ok, "wall_s": wall,
                   "runs_per_min": ok / wall * 60, "steps_per_s": steps / wall,
                   "cpu_ms_per_step": {k: (after[k] - before[k]) / max(steps, 1) * 1000 for k in after}}
            if counter is not None:
                row["router_msgs_per_s"] = counter.count / wall
                row["router_mb_per_s"] = counter.bytes / wall / 1e6
            rows.append(row)
            print(format_row(row), flush=True)
        for learner in learners:
            learner.stop()
        api.stop()
        client.close()
    return rows


def format_row(row: dict) -> str:
    cpu = row["cpu_ms_per_step"]
    text = (f"| {row['learners']} | {row['robots']} | {row['runs']} | {row['wall_s']:.1f} | {row['runs_per_min']:.0f} "
            f"| {row['steps_per_s']:.0f} | {cpu['router']:.2f} | {cpu['sim']:.2f} | {cpu['learners']:.2f} "
            f"| {cpu['api']:.2f} |")
    if "router_msgs_per_s" in row:
        text += f" router: {row['router_msgs_per_s']:.0f} msg/s, {row['router_mb_per_s']:.2f} MB/s"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--runs-per-robot", type=int, default=2)
    parser.add_argument("--learners", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--robots", type=int, nargs="+", default=[4, 8, 16])
    args = parser.parse_args()
    robot_ids = [f"fleet-{k}" for k in range(max(args.robots))]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory() as directory, ProcessGroup(Path(directory) / "logs") as group:
        tmp = Path(directory)
        start_router(group, endpoint)
        t0 = time.perf_counter()
        start_sim(group, endpoint, robot_ids, timeout_s=600)
        print(f"{len(robot_ids)} robots in one process ready in {time.perf_counter() - t0:.0f} s; "
              f"load average {os.getloadavg()[0]:.1f}", flush=True)
        print("| learners | robots | runs | wall (s) | runs/min | steps/s | CPU ms/step: router | sim | learners "
              "| gateway |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        counter_session = open_session("client", connect=[endpoint])
        try:
            fleet(tmp, endpoint, group, robot_ids, args, counter_session)
        finally:
            counter_session.close()
        print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
