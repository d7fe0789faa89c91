"""Frames per second of TendrilScene.render() on this machine, with and without the image cache.

Run: .venv/bin/python bench/bench_render.py
Each measurement cycles through all 15 planar states, so the uncached figure
includes posing the robot and a full SAPIEN render + read-back per frame.
"""

from __future__ import annotations

import time

from tendril.files import load_scenario
from tendril.robot_sim.scene import TendrilScene

FRAMES = 300


def frames_per_second(scene: TendrilScene, frames: int = FRAMES) -> float:
    n = scene.lattice.n_states
    for state in range(n):  # warm up (and fill the cache, if on)
        scene.set_state(state)
        scene.render()
    start = time.perf_counter()
    for i in range(frames):
        scene.set_state(i % n)
        scene.render()
    return frames / (time.perf_counter() - start)


def main() -> None:
    base = load_scenario("planar")
    started = time.perf_counter()
    warm = TendrilScene(base)  # keeps the render pipeline set up for the scenes below
    warm.render()
    print(f"first picture in a process: {time.perf_counter() - started:.2f} s (scene build + pipeline set-up)")
    for size in (64, 128):
        camera = base.camera.model_copy(update={"width": size, "height": size})
        scenario = base.model_copy(update={"camera": camera})
        for cache in (False, True):
            with TendrilScene(scenario, cache_images=cache) as scene:
                fps = frames_per_second(scene)
            print(f"{size}x{size}  cache={'on ' if cache else 'off'}  {fps:10.1f} frames/s")
    warm.close()


if __name__ == "__main__":
    main()
