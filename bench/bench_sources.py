"""Real-flight sources on their emulators: control rate and jitter, video recorded, latency, recorder CPU.

Each emulator runs in its own process (``mghdata emulate tello``: 960x720 H.264 at 30 fps on the SDK
ports of 127.0.0.1; ``mghdata emulate mavlink``: tcp 127.0.0.1:5760), so the CPU figure is the
recorder's alone: this process flies the expert pilot (towards the target, as ``record --pilot
expert`` does) through the safety guard for ``--seconds`` and records to MCAP (the MAVLink vehicle
with ``--camera render``). From the log: the control period's p50/p99 within episodes (a take-off
between episodes is not a control period; episodes and safety events are counted so a reader sees
them), target 5 Hz with p99 jitter under 20 ms; video access units and camera frames per second
(target: the Tello's full 30 fps), and the recorder's CPU in cores (target: under one). Command-to-
state latency: from a forward command to the first telemetry that moves with it; command-to-frame: to
the arrival of the first camera frame that shows the turn (decoding not included); both with the vehicle
polled at 20 Hz (at the 5 Hz control rate the answer could only be a multiple of 200 ms).

Each source is flown once per ``--neighbour`` count: that many CPU-bound neighbour processes (busy
loops) run beside the recorder and the emulator while it records (0: none), so the jitter row says what
a loaded machine does to the control tick. ``--encode`` picks where the frames are JPEG-encoded and
written: ``worker`` (the recorder's log worker, the default) or ``inline`` (on the control thread, as
before the worker: the baseline); frames the worker had to drop are counted.

Usage: python bench/bench_sources.py [--source tello,mavlink] [--seconds 20] [--camera-size 960x720]
       [--neighbour 0,2] [--encode worker,inline]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from _common import report
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_CAMERA, TOPIC_EPISODE, TOPIC_SAFETY_EVENTS, TOPIC_VIDEO
from mghdata.quadroom.pilots import ExpertPilot
from mghdata.recorder import FRAME_BACKLOG, RecordBudget, record
from mghdata.vehicles.base import Vehicle
from mghdata.vehicles.guard import guarded
from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle
from mghdata.vehicles.tello import TelloConfig, TelloVehicle


def _emulator(args: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "mghdata.cli", "emulate", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    time.sleep(4.0)   # imports and the simulator's first render
    if proc.poll() is not None:
        raise SystemExit(f"the emulator did not start: {proc.stderr.read().decode()[-500:]}")
    return proc


@contextlib.contextmanager
def _neighbour(processes: int) -> Iterator[None]:
    """``processes`` busy loops beside this one: a CPU-bound neighbour (a training job, a build)."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(processes)]
    try:
        yield
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()


LATENCY_POLL_HZ = 20.0


def _latency(make: Callable[[float], Vehicle], trials: int = 10) -> tuple[list[float], list[float]]:
    """Seconds from a forward-and-turn command to the first telemetry with forward speed, and to the first
    camera frame (by its arrival time) that differs from the hover's by more than the hover's own flicker."""
    to_state, to_frame = [], []
    with make(LATENCY_POLL_HZ) as vehicle:
        vehicle.start_episode()
        for trial in range(trials):
            frames = []
            for _ in range(int(1.6 * LATENCY_POLL_HZ)):   # 1.6 s of hover, commanded every tick
                vehicle.command(np.zeros(4))
                frames += [f.image.astype(np.int16) for f in vehicle.observe().frames]
            reference = frames[-1] if frames else None
            flicker = max((np.abs(a - b).mean() for a, b in zip(frames[-6:], frames[-5:])), default=0.0)
            move = np.array([0.0, 0.6, 0.0, 0.8 if trial % 2 == 0 else -0.8])
            sent, sent_ns = time.monotonic(), time.time_ns()
            state_seen = frame_seen = False
            while time.monotonic() - sent < 2.0 and not (state_seen and (frame_seen or reference is None)):
                vehicle.command(move)
                obs = vehicle.observe()
                if not state_seen and obs.state[0] >= 0.1:
                    state_seen = True
                    to_state.append(time.monotonic() - sent)
                for frame in obs.frames if reference is not None and not frame_seen else []:
                    if np.abs(frame.image.astype(np.int16) - reference).mean() > max(3 * flicker, 2.0):
                        frame_seen = True
                        to_frame.append((frame.timestamp_ns - sent_ns) / 1e9)
                        break
        vehicle.land()
    return to_state, to_frame


def measure(source: str, seconds: float, camera_size: str, neighbour: int = 0, encode: str = "worker") -> dict:
    if source == "tello":
        config = TelloConfig(host="127.0.0.1", local_host="127.0.0.1")
        emulator_args = ["tello", "--camera-size", camera_size]

        def make(rate_hz: float = config.control_rate_hz) -> Vehicle:
            return TelloVehicle(replace(config, control_rate_hz=rate_hz))
    else:
        w, h = (int(v) for v in camera_size.split("x"))
        mav = MavlinkConfig(url="tcp:127.0.0.1:5760", camera="render", camera_size=(w, h))
        emulator_args = ["mavlink", "--url", "tcp:127.0.0.1:5760"]

        def make(rate_hz: float = mav.control_rate_hz) -> Vehicle:
            return MavlinkVehicle(replace(mav, control_rate_hz=rate_hz))
    emulator = _emulator(emulator_args)
    try:
        with tempfile.TemporaryDirectory() as tmp, _neighbour(neighbour):
            path = Path(tmp) / f"{source}.mcap"
            cpu0, wall0 = os.times(), time.perf_counter()
            with guarded(make()) as vehicle:
                steps = int(seconds * vehicle.control_rate_hz)   # one episode of that many control ticks
                summary = record(vehicle, ExpertPilot(), path, RecordBudget(samples=steps, max_steps=steps),
                                 seed=1, source=source, progress=False,
                                 backlog=FRAME_BACKLOG if encode == "worker" else 0)
            cpu1, wall = os.times(), time.perf_counter() - wall0
            times: dict[str, list[int]] = defaultdict(list)
            starts = []
            for m in FlightLogReader(path).messages():
                times[m.topic].append(m.log_time_ns)
                if m.topic == TOPIC_EPISODE and m.json().get("event") == "start":
                    starts.append(m.log_time_ns)
            to_state, to_frame = _latency(make)
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    action_ns = np.array(times[TOPIC_ACTION])
    episode = np.searchsorted(np.array(starts), action_ns, side="right")
    period = (np.diff(action_ns) / 1e9)[np.diff(episode) == 0]   # within an episode only
    span = (action_ns[-1] - action_ns[0]) / 1e9
    cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    return {"source": f"{source} (emulator)", "camera": camera_size, "neighbour_procs": neighbour, "encode": encode,
            "seconds": round(span, 1),
            "episodes": len(starts), "safety_events": len(times[TOPIC_SAFETY_EVENTS]),
            "control_hz": round(1 / float(np.mean(period)), 2),
            "period_p50_ms": round(float(np.percentile(period, 50)) * 1e3, 1),
            "period_p99_ms": round(float(np.percentile(period, 99)) * 1e3, 1),
            "jitter_p99_ms": round(float(np.percentile(np.abs(period - 0.2), 99)) * 1e3, 1),
            "video_units_per_s": round(len(times[TOPIC_VIDEO]) / span, 1),
            "frames_per_s": round(len(times[TOPIC_CAMERA]) / span, 1), "frames_dropped": summary.frames_dropped,
            "recorder_cpu_cores": round(cpu / wall, 2),
            "command_to_state_ms_mean": round(float(np.mean(to_state)) * 1e3, 1) if to_state else None,
            "command_to_frame_ms_mean": round(float(np.mean(to_frame)) * 1e3, 1) if to_frame else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", default="tello,mavlink")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--camera-size", default="960x720")
    parser.add_argument("--neighbour", default="0,2", help="CPU-bound neighbour processes, one row per count")
    parser.add_argument("--encode", default="worker", help="worker (the default) and/or inline (the baseline)")
    args = parser.parse_args()
    rows = [measure(source, args.seconds, args.camera_size, int(neighbour), encode)
            for source in args.source.split(",") for neighbour in args.neighbour.split(",")
            for encode in args.encode.split(",")]
    report("sources", rows, {"target": "5 Hz, p99 jitter < 20 ms (with a CPU-bound neighbour too), "
                                       "30 fps at 960x720, < 1 core", "cores": os.cpu_count()})


if __name__ == "__main__":
    main()
