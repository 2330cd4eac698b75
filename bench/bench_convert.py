"""MCAP -> LeRobot conversion speed at 64x64, beside lerobot alone writing the same frames (the floor).

The floor is lerobot's own cost for these frames: ``LeRobotDataset.create``,
``add_frame`` per frame, ``save_episode`` per episode and ``finalize``, fed with
frames already decoded and resized in memory. Ours additionally reads the MCAP,
decompresses chunks and decodes and resizes every JPEG, overlapped with lerobot's
writing on a second thread; "decode_then_write" is the same work done one after the other.

Usage: python bench/bench_convert.py [--samples 2000] [--camera 320x240]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import datasets
import numpy as np

from _common import report
from mghdata.lerobot.bridge import IMAGE_KEY, TASK, iter_log_episodes, mcap_to_lerobot, quad_features
from mghdata.log.reader import FlightLogReader, decode_image
from mghdata.quadroom.pilots import ExpertPilot
from mghdata.quadroom.room import CameraSpec
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.sim import SimConfig, SimQuad


def floor(log: Path, out: Path) -> tuple[float, float, int]:
    """lerobot alone: the same frames, pre-decoded, written the same way; returns (decode_s, write_s, frames)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    decode_start = time.perf_counter()
    episodes = []
    for ep in iter_log_episodes(FlightLogReader(log)):
        images = [cv2.resize(decode_image(j), (64, 64), interpolation=cv2.INTER_AREA) for j in ep.jpegs]
        episodes.append((ep, images))
    decode_s = time.perf_counter() - decode_start
    start = time.perf_counter()
    ds = LeRobotDataset.create(repo_id="bench/floor", fps=5, features=quad_features(64), root=out, use_videos=False)
    frames = 0
    for ep, images in episodes:
        for k, image in enumerate(images):
            ds.add_frame({IMAGE_KEY: image, "observation.state": np.asarray(ep.states[k], np.float32),
                          "observation.achieved_goal": np.asarray(ep.goals[k], np.float32),
                          "observation.desired_goal": np.zeros(4, np.float32),
                          "action": np.asarray(ep.actions[k] if k < len(ep.actions) else [0.0] * 4, np.float32),
                          "next.reward": np.zeros(1, np.float32), "next.done": np.zeros(1, bool),
                          "next.success": np.zeros(1, bool), "task": TASK})
            frames += 1
        ds.save_episode()
    ds.finalize()
    return decode_s, time.perf_counter() - start, frames


def ours(log: Path, out: Path) -> tuple[float, int]:
    start = time.perf_counter()
    summary = mcap_to_lerobot(log, out, image_size=64, progress=False)
    return time.perf_counter() - start, summary.frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--camera", default="320x240")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    datasets.disable_progress_bars()
    width, height = (int(v) for v in args.camera.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        log = tmp / "room.mcap"
        record(SimQuad(SimConfig(camera=CameraSpec(width, height), camera_fps=5.0)), ExpertPilot(), log,
               RecordBudget(samples=args.samples), seed=0, progress=False)
        ours(log, tmp / "warmup")  # imports and first-use costs out of the measurement
        rows = []
        for repeat in range(args.repeats):
            t_decode, t_floor, n_floor = floor(log, tmp / f"floor{repeat}")
            t_ours, n_ours = ours(log, tmp / f"ours{repeat}")
            assert n_floor == n_ours
            rows.append({"repeat": repeat, "frames": n_ours, "floor_s": t_floor, "ours_s": t_ours,
                         "decode_then_write_s": t_decode + t_floor, "floor_fps": n_floor / t_floor,
                         "ours_fps": n_ours / t_ours, "ours/floor": t_ours / t_floor,
                         "ours/decode_then_write": t_ours / (t_decode + t_floor)})
    ratios = sorted(r["ours/floor"] for r in rows)
    report("bench_convert", rows, {"camera": args.camera, "target": "ours/floor <= 1.25",
                                   "median ours/floor": ratios[len(ratios) // 2]})
    print(f"median ours/floor: {ratios[len(ratios) // 2]:.2f}")


if __name__ == "__main__":
    main()
