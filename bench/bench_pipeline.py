"""Benchmark: the learner through the real pipeline (router, robot service, learner as processes).

    .venv/bin/python bench/bench_pipeline.py [--protocol] [--gateway-steps 10] [--k 8]

1. --protocol: Table I's protocol (150 runs x 1500 iterations) with link `none`:
   wall time and steps per second (goal: <= 5 minutes on 2 cores).
2. Link `gateway` (1.3 s one way): one robot's step time against the physical
   limit, twice the one-way delay (goal: p50 <= 2 x delay + 5 ms); and the
   throughput of K executions side by side on K robots against K / (2 x delay)
   (goal: >= 90 %).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tendril.experiments.pipeline import pipeline_session, run_remote
from tendril.experiments.table_protocol import protocol_starts
from tendril.files import load_scenario
from tendril.learner.remote import retransmit_after
from tendril.link import LINK_PROFILES
from tendril.robot_client import RobotClient


def protocol(robots: int) -> None:
    scenario = load_scenario("planar")
    ids = [f"bench-{k}" for k in range(robots)]
    starts = protocol_starts(scenario.lattice()).tolist()
    with pipeline_session("planar", ids) as session:
        t0 = time.perf_counter()
        run_remote(session, scenario, ids, starts, 0, scenario.learning.iterations, f"bench-{time.time_ns()}")
        wall = time.perf_counter() - t0
    steps = len(starts) * scenario.learning.iterations
    print(f"planar protocol over Zenoh, {robots} robots, link none: {wall:.1f} s, {steps / wall:.0f} steps/s "
          f"({steps} steps; learner start-up excluded, robot start-up excluded)")


def gateway(steps: int, k: int) -> None:
    link = LINK_PROFILES["gateway"]
    limit_s = 2 * link.delay_ms / 1000
    ids = [f"moon-{i}" for i in range(k)]
    scenario = load_scenario("planar")
    with pipeline_session("planar", ids, link_args=("--link-profile", "gateway")) as session:
        # K clients step at once: K times the samples of a step's time in the same wall time
        times: list[float] = []

        def stepper(robot: str) -> None:
            client = RobotClient(session, robot, retransmit_s=retransmit_after(link), attempts=20)
            client.reset(7)  # a robot takes steps only from the run that placed it
            for i in range(steps):
                t0 = time.perf_counter()
                client.step(5 if i % 2 == 0 else 3)  # right, left: real moves
                times.append(time.perf_counter() - t0)
            client.close()

        threads = [threading.Thread(target=stepper, args=(robot,)) for robot in ids]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        p50 = float(np.median(times))
        print(f"gateway link, {len(times)} steps ({k} robots x {steps}): p50 {p50 * 1000:.1f} ms, p90 "
              f"{np.percentile(times, 90) * 1000:.1f} ms, physical limit {limit_s * 1000:.0f} ms; "
              f"p50 - limit = {(p50 - limit_s) * 1000:+.1f} ms (goal <= +5 ms); "
              f"{sum(t > 1.5 * limit_s for t in times)} steps waited for a retransmission")
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_remote(session, scenario, ids, [7] * k, 0, steps, f"moon-{time.time_ns()}", runs_dir=Path(tmp))
            wall = time.perf_counter() - t0
        # each execution also resets once: steps + 1 round trips
        rate = k * (steps + 1) / wall
        ideal = k / limit_s
        print(f"gateway link, {k} executions of the learner on {k} robots: {rate:.2f} steps/s against "
              f"K/(2 x delay) = {ideal:.2f} ({100 * rate / ideal:.0f} %)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", action="store_true", help="also run Table I's protocol (about 4 minutes)")
    parser.add_argument("--robots", type=int, default=15, help="robots for the protocol")
    parser.add_argument("--gateway-steps", type=int, default=10)
    parser.add_argument("--k", type=int, default=8, help="parallel executions under the gateway link")
    args = parser.parse_args()
    if args.protocol:
        protocol(args.robots)
    gateway(args.gateway_steps, args.k)


if __name__ == "__main__":
    main()
