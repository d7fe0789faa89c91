"""Benchmark: Table I's protocol (150 runs x 1500 iterations) on a feature table,
vectorised against the plain one-execution-at-a-time loop, in one process.

    .venv/bin/python bench/bench_core.py [--repeats 5] [--loop-runs 150]

Prints both wall times, the ratio, and checks that both give the same thetas.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.qac import train_offline
from tendril.experiments.table_protocol import protocol_starts, run_table_protocol
from tendril.files import load_feature_table, load_scenario

FEATURES = Path(__file__).parents[1] / "scenarios" / "features" / "planar-paper.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="vectorised repeats (the best is reported)")
    parser.add_argument("--loop-runs", type=int, default=150, help="runs of the plain loop (all 150 by default)")
    args = parser.parse_args()

    scenario = load_scenario("planar")
    lattice = scenario.lattice()
    env = FeatureTableEnv(lattice, load_feature_table(FEATURES))
    starts = protocol_starts(lattice)

    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        result = run_table_protocol(lattice, env, scenario.learning, seed=0)
        times.append(time.perf_counter() - t0)
    vector_s = min(times)

    t0 = time.perf_counter()
    loop_theta = [train_offline(lattice, env, scenario.learning, 0, r, int(starts[r]))[0].theta
                  for r in range(args.loop_runs)]
    loop_s = (time.perf_counter() - t0) * len(starts) / args.loop_runs
    same = all(np.array_equal(t, result.final_theta[r]) for r, t in enumerate(loop_theta))

    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, numpy {np.__version__}")
    print(f"vectorised, 150 runs x 1500 iterations: best {vector_s:.3f} s of {args.repeats} "
          f"(median {float(np.median(times)):.3f} s)")
    label = "" if args.loop_runs == len(starts) else f" (extrapolated from {args.loop_runs} runs)"
    print(f"plain loop, one execution at a time:    {loop_s:.2f} s{label}")
    print(f"ratio: {loop_s / vector_s:.0f}x; same theta bit for bit: {same}")


if __name__ == "__main__":
    main()
