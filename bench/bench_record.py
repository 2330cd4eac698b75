"""Recording throughput: simulated 960x720 camera at 30 fps plus 5 Hz control, on one core.

The recorder renders, JPEG-encodes and logs every camera frame, detects the target
on the latest frame each tick and logs state, pose, label and action. "Core share"
is CPU seconds per second of flight: the part of one core that recording in real
time needs (the target is under 0.5).

Usage: python bench/bench_record.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2

from _common import pin_to_one_core, report
from mghdata.quadroom.pilots import ExpertPilot
from mghdata.quadroom.room import CameraSpec
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.sim import SimConfig, SimQuad


def measure(width: int, height: int, fps: float, seconds: float) -> dict:
    vehicle = SimQuad(SimConfig(camera=CameraSpec(width, height), camera_fps=fps))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        wall, cpu = time.perf_counter(), time.process_time()
        summary = record(vehicle, ExpertPilot(), path, RecordBudget(duration=seconds), seed=0, progress=False)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        size_mb = path.stat().st_size / 1e6
    flight_s = summary.samples / vehicle.control_rate_hz
    return {"camera": f"{width}x{height}@{fps:g}", "flight_s": flight_s, "wall_s": wall,
            "realtime_x": flight_s / wall, "core_share": cpu / flight_s, "frames_per_s": flight_s * fps / wall,
            "MB_per_min": size_mb / flight_s * 60}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of flight to record")
    args = parser.parse_args()
    core = pin_to_one_core()
    cv2.setNumThreads(1)
    rows = [measure(960, 720, 30.0, args.seconds), measure(320, 240, 15.0, args.seconds)]
    report("bench_record", rows, {"core": core, "target": "960x720@30 in real time with core_share < 0.5"})


if __name__ == "__main__":
    main()
