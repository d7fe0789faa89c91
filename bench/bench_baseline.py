"""Benchmark: the deep-RL baseline's committed measurement, timed (goal: PPO under 15 minutes on 2 cores).

    .venv/bin/python bench/bench_baseline.py [--out DIR] [--algo ppo --algo sac] [--steps N]

Runs `tendril experiment baseline` as a user would (its own process: imports,
the scene's first picture and QAC included) and prints, per method, the wall
time its JSON reports and the run's total, beside the machine's load average
before and after (the machine may be shared: the figures are only as good as
the load says).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOAL_S = 15 * 60


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="keep the report here (default: a temporary folder)")
    parser.add_argument("--algo", action="append", choices=["ppo", "sac"], help="default: ppo and sac")
    parser.add_argument("--steps", type=int, help="override each method's default steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or Path(scratch)
        command = [sys.executable, "-m", "tendril", "experiment", "baseline", "--out", str(out), "--seed",
                   str(args.seed), *[f"--algo={a}" for a in args.algo or ["ppo", "sac"]],
                   *(["--steps", str(args.steps)] if args.steps else [])]
        load_before = os.getloadavg()
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        total = time.perf_counter() - started
        report = json.loads((out / "baseline.json").read_text())
    load_after = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {load_before[0]:.1f} {load_before[1]:.1f} {load_before[2]:.1f}, "
          f"after {load_after[0]:.1f} {load_after[1]:.1f} {load_after[2]:.1f}; {os.cpu_count()} CPUs")
    for name, method in report["methods"].items():
        reached = method["steps_to_95"]
        print(f"{name:4s} {method['steps']:>7,} steps  {method['wall_time_s']:7.1f} s  "
              f"steps to 95 %: best view {reached['best_view']}, any view {reached['goal_in_view']}")
    ppo = report["methods"].get("ppo")
    verdict = "" if ppo is None else (f"; PPO {ppo['wall_time_s'] / 60:.1f} min: goal <= {GOAL_S // 60} min "
                                      f"{'met' if ppo['wall_time_s'] <= GOAL_S else 'NOT met'}")
    print(f"whole command {total:.0f} s{verdict}")


if __name__ == "__main__":
    main()
