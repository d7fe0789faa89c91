"""Round trip of one step over Zenoh, and the link layer's own cost.

Starts `tendril router` and `tendril sim` as their own processes (the real
deployment shape) and drives them from this process with RobotClient: the
time from publishing a step to holding its decoded image, with link `none`.

    .venv/bin/python bench/bench_step_roundtrip.py [--steps 500] [--robots 4]

Reported: p50/p90/p99 in ms for one robot (stay steps, which skip the
transition check, and moves, which include it), for several robots of one
sim process stepped concurrently, the robot's own work per command when
every picture is rendered afresh (the service caches one picture per state),
and the link layer at zero delay against a direct call. Goal: step round
trip p50 <= 3 ms at 64x64.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from tendril.files import load_scenario
from tendril.link import LINK_PROFILES, Link, LinkSettings, Scheduler, favour_latency, seeded_rng
from tendril.robot_client import RobotClient
from tendril.robot_sim.commands import CommandHandler
from tendril.robot_sim.scene import TendrilScene
from tendril.wire import Command
from tendril.zenoh_config import open_session

TENDRIL = Path(sys.executable).parent / "tendril"
STRAIGHT = 7  # planar S8
STAY, LEFT, RIGHT = 1, 3, 5


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def start(*args: str, ready: str, count: int = 1) -> subprocess.Popen:
    process = subprocess.Popen([str(TENDRIL), *args], stdout=subprocess.PIPE, text=True)
    seen = 0
    for line in process.stdout:
        seen += ready in line
        if seen == count:
            return process
    raise SystemExit(f"`tendril {' '.join(args)}` ended before it was ready")


def percentiles(ms: list[float]) -> str:
    p50, p90, p99 = np.percentile(ms, [50, 90, 99])
    return f"p50 {p50:6.2f}  p90 {p90:6.2f}  p99 {p99:6.2f} ms  (n={len(ms)})"


def round_trips(client: RobotClient, actions: list[int]) -> list[float]:
    """ms from sending each step to holding its decoded image."""
    times = []
    for action in actions:
        start_s = time.perf_counter()
        client.step(action).image()
        times.append((time.perf_counter() - start_s) * 1000)
    return times


def bench_robots(endpoint: str, robots: list[str], steps: int) -> None:
    session = open_session("client", connect=[endpoint])
    clients = [RobotClient(session, robot) for robot in robots]
    try:
        for client in clients:
            client.reset(STRAIGHT)
            round_trips(client, [RIGHT, LEFT] * 5 + [STAY] * 5)  # warm up: every picture rendered once
        solo = clients[0]
        print(f"1 robot, stay steps:   {percentiles(round_trips(solo, [STAY] * steps))}")
        print(f"1 robot, moving steps: {percentiles(round_trips(solo, [RIGHT, LEFT] * (steps // 2)))}")
        with ThreadPoolExecutor(len(clients)) as pool:
            for name, actions in (("stay", [STAY] * steps), ("moving", [RIGHT, LEFT] * (steps // 2))):
                times = [t for ts in pool.map(round_trips, clients, [actions] * len(clients)) for t in ts]
                print(f"{len(clients)} robots at once, {name} steps: {percentiles(times)}")
    finally:
        for client in clients:
            client.close()
        session.close()


def bench_robot_side(steps: int) -> None:
    """What one command costs the robot itself, rendering every picture afresh (no image cache)."""
    scenario = load_scenario("planar")
    with TendrilScene(scenario, cache_images=False) as scene:
        handler = CommandHandler(scene)
        handler.handle(Command(run="bench", seq=0, op="reset", state=STRAIGHT).to_json())
        times = []
        for seq in range(1, steps + 1):
            command = Command(run="bench", seq=seq, op="step", action=(RIGHT, LEFT)[seq % 2]).to_json()
            start_s = time.perf_counter()
            handler.handle(command)
            times.append((time.perf_counter() - start_s) * 1000)
    print(f"robot side per moving step, uncached 64x64 render + PNG: {percentiles(times)}")


def bench_link_overhead(calls: int = 200_000) -> None:
    scheduler = Scheduler()
    deliver = [].clear  # a delivery that costs next to nothing, so the link itself is what is timed

    def per_call_ns(send) -> float:
        start_s = time.perf_counter()
        for _ in range(calls):
            send(deliver)
        return (time.perf_counter() - start_s) / calls * 1e9

    direct = per_call_ns(lambda f: f())
    perfect = Link(LINK_PROFILES["none"], scheduler, seeded_rng(1))
    drawing = Link(LinkSettings(loss=1e-12), scheduler, seeded_rng(1))  # zero delay, but draws every fate
    print(f"link at zero delay: direct call {direct:6.0f} ns, link 'none' {per_call_ns(perfect.send):6.0f} ns,"
          f" link drawing fates {per_call_ns(drawing.send):6.0f} ns per message")

    delayed = Link(LinkSettings(delay_ms=1.0), scheduler, seeded_rng(1))
    lateness = []
    for _ in range(500):
        due = time.monotonic() + 0.001
        delayed.send(lambda due=due: lateness.append((time.monotonic() - due) * 1000))
        time.sleep(0.002)
    time.sleep(0.01)
    print(f"scheduler lateness at 1 ms delay: {percentiles(lateness)}")
    scheduler.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--robots", type=int, default=4)
    args = parser.parse_args()
    favour_latency()

    bench_link_overhead()
    bench_robot_side(args.steps)
    endpoint = free_endpoint()
    robots = [f"bench-{i}" for i in range(args.robots)]
    router = start("router", "--listen", endpoint, ready="tendril router ready")
    sim = None
    try:
        robot_flags = [flag for robot in robots for flag in ("--robot", robot)]
        sim = start("sim", "--connect", endpoint, *robot_flags, ready="tendril sim ready", count=len(robots))
        bench_robots(endpoint, robots, args.steps)
    finally:
        for process in (sim, router):
            if process is not None:
                process.send_signal(signal.SIGINT)
                process.wait(timeout=15)


if __name__ == "__main__":
    main()
