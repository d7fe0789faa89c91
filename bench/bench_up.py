"""Benchmark: time from `tendril up` to the first policy served over REST (after set-up).

    .venv/bin/python bench/bench_up.py [--repeats 3] [--with-insecure]

Runs `tendril up --exit-after-train` in a fresh data folder on free ports and reads the two
times it prints: all services up, and the learned policy fetched over REST. Goal: <= 60 s.
``--with-insecure`` runs `tendril up --insecure` after each secure run, side by side: the
secure plane makes its certificates and starts one robot process per robot.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

from tendril.processes import free_port


def once(*flags: str) -> tuple[float, float, float]:
    with tempfile.TemporaryDirectory() as data:
        argv = [sys.executable, "-m", "tendril", "up", "--exit-after-train", "--data", data,
                "--router-port", str(free_port()), "--port", str(free_port()), *flags]
        t0 = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True, timeout=600, env={**os.environ, "COLUMNS": "200"})
        wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(done.stdout + done.stderr)
    text = " ".join(done.stdout.split())
    up = float(re.search(r"system up in ([\d.]+) s", text).group(1))
    served = float(re.search(r"([\d.]+) s after start", text).group(1))
    return up, served, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--with-insecure", action="store_true", help="also time `tendril up --insecure`")
    args = parser.parse_args()
    for k in range(args.repeats):
        for name, flags in (("secure", ()), ("insecure", ("--insecure",)))[:2 if args.with_insecure else 1]:
            up, served, wall = once(*flags)
            print(f"run {k + 1} {name:8s}: services up {up:.1f} s, first policy over REST {served:.1f} s, "
                  f"whole command {wall:.1f} s (goal <= 60 s)")


if __name__ == "__main__":
    main()
