"""Simulator speed: QuadRoom steps per second on one core, at 64x64 and at 960x720.

Usage: python bench/bench_sim.py [--steps 4000]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from _common import pin_to_one_core, report
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.room import CameraSpec
from mghdata.vehicles.sim import SimConfig, SimQuad


def env_steps_per_second(steps: int, policy: str) -> float:
    env = QuadRoomEnv()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        action = rng.uniform(-1, 1, 3).astype(np.float32) if policy == "random" else np.zeros(3, np.float32)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def vehicle_steps_per_second(width: int, height: int, steps: int) -> float:
    sim = SimQuad(SimConfig(camera=CameraSpec(width, height), camera_fps=5.0))
    sim.start_episode(0)
    start = time.perf_counter()
    for i in range(steps):
        sim.command(np.array([0.1 * np.sin(i / 7), 0.05, 0.02 * np.cos(i / 5), 0.0]))
        if sim.observe().collided:
            sim.start_episode(i)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3, help="the table shows the median of the repeats")
    args = parser.parse_args()

    def median(measure, *a) -> float:
        return float(np.median([measure(*a) for _ in range(args.repeats)]))

    core = pin_to_one_core()
    rows = []
    for threads in (0, 1):
        cv2.setNumThreads(threads if threads else cv2.getNumberOfCPUs())
        label = "opencv threads=1" if threads else "opencv default threads"
        for policy in ("hover", "random"):
            rows.append({"what": f"QuadRoom-v0 env.step 64x64, {policy}", "opencv": label,
                         "steps_per_s": median(env_steps_per_second, args.steps, policy)})
    cv2.setNumThreads(1)
    for w, h, n in ((320, 240, args.steps // 4), (960, 720, args.steps // 20)):
        rows.append({"what": f"SimQuad step + render {w}x{h}", "opencv": "opencv threads=1",
                     "steps_per_s": median(vehicle_steps_per_second, w, h, n)})
    report("bench_sim", rows, {"core": core, "target": ">= 2000 steps/s at 64x64 on one core"})


if __name__ == "__main__":
    main()
