"""Recording: budgets, determinism, and interruption at random points (SIGINT, SIGTERM, kill -9)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.info import info
from dataset_tools.recover import recover
from dataset_tools.validate import validate
from mghdata.errors import BadArgumentError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_STATE
from mghdata.log.writer import FlightLogWriter
from mghdata.quadroom.pilots import ExpertPilot, RandomPilot
from mghdata.quadroom.room import CameraSpec
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.sim import SimConfig, SimQuad

SMALL = ["--camera-size", "64x48", "--camera-fps", "5"]


def _vehicle() -> SimQuad:
    return SimQuad(SimConfig(camera=CameraSpec(64, 48), camera_fps=5.0))


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in FlightLogReader(path).messages()]


def test_budgets_stop_where_asked(tmp_path: Path) -> None:
    s = record(_vehicle(), RandomPilot(), tmp_path / "a.mcap", RecordBudget(samples=50), seed=0, progress=False)
    assert s.samples >= 50 and info(tmp_path / "a.mcap")["samples"] == s.samples
    s = record(_vehicle(), RandomPilot(), tmp_path / "b.mcap", RecordBudget(episodes=3), seed=0, progress=False)
    assert s.episodes == 3
    s = record(_vehicle(), RandomPilot(), tmp_path / "c.mcap", RecordBudget(duration=4.0), seed=0, progress=False)
    assert info(tmp_path / "c.mcap")["duration_s"] >= 4.0
    for bad in (dict(samples=0), dict(), dict(samples=5, episodes=2), dict(duration=-1.0)):
        with pytest.raises(BadArgumentError):
            RecordBudget(**bad)


def test_same_seed_records_the_same_flights(tmp_path: Path) -> None:
    for name in ("a", "b", "c"):
        seed = 4 if name != "c" else 5
        record(_vehicle(), ExpertPilot(), tmp_path / f"{name}.mcap", RecordBudget(episodes=2), seed=seed,
               progress=False)
    a, b, c = (_messages(tmp_path / f"{n}.mcap") for n in "abc")
    assert a == b and a != c


def test_writer_killed_mid_recording_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    snapshot = tmp_path / "killed.mcap"
    writer = FlightLogWriter(path, {"source": "test"}, chunk_size=2_000, flush_interval=3600)
    sizes = []
    for i in range(300):
        payload = {"episode": 0, "step": i, "velocity": [float(i)] * 3, "acceleration": [0.0] * 3}
        writer.write_json(TOPIC_STATE, 1_000 + i, payload)
        sizes.append(len(str(payload)))
    snapshot.write_bytes(path.read_bytes())  # what a kill -9 now leaves on disk
    recover(snapshot, tmp_path / "recovered.mcap")
    recovered = _messages(tmp_path / "recovered.mcap")
    lost = 300 - len(recovered)
    assert 0 <= lost and sum(sizes[len(recovered):]) < 2_000 + max(sizes)  # only the open chunk
    writer.close()
    assert len(_messages(path)) == 300


def _start_recording(path: Path, seed: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "mghdata.cli", "record", "--samples", "1000000", "--seed", str(seed),
           *SMALL, "-o", str(path)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "200"})


def _wait_for_file(proc: subprocess.Popen, path: Path, min_bytes: int = 20_000) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= min_bytes:
            return
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    raise AssertionError("the recording never started")


@pytest.mark.parametrize("sig,delay", [(signal.SIGINT, 0.3), (signal.SIGINT, 1.7), (signal.SIGTERM, 0.9)])
def test_signal_closes_the_log_with_nothing_lost(tmp_path: Path, sig: int, delay: float) -> None:
    path = tmp_path / "flight.mcap"
    proc = _start_recording(path, seed=7)
    _wait_for_file(proc, path)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("interrupted:") and "Traceback" not in err
    samples = int(err.split(" samples")[0].split()[-1])
    assert validate(path) == []  # complete: summary, index, every episode closed
    assert sum(1 for m in FlightLogReader(path).messages([TOPIC_ACTION])) == samples


@pytest.mark.parametrize("delay", [0.2, 1.3])
def test_kill_9_leaves_a_recoverable_prefix(tmp_path: Path, delay: float) -> None:
    path = tmp_path / "flight.mcap"
    proc = _start_recording(path, seed=8)
    _wait_for_file(proc, path)
    time.sleep(delay)
    proc.kill()
    proc.wait(timeout=30)
    result = recover(path, tmp_path / "recovered.mcap")
    assert result["messages"] > 0
    recovered = _messages(tmp_path / "recovered.mcap")
    episodes = max(FlightLogReader(tmp_path / "recovered.mcap").messages([TOPIC_STATE]),
                   key=lambda m: m.log_time_ns).json()["episode"] + 1
    reference = tmp_path / "reference.mcap"
    record(_vehicle(), ExpertPilot(), reference, RecordBudget(episodes=episodes), seed=8, progress=False)
    assert recovered == _messages(reference)[: len(recovered)]


def test_interrupted_log_still_converts(tmp_path: Path) -> None:
    from mghdata.lerobot.bridge import mcap_to_lerobot

    path = tmp_path / "flight.mcap"
    proc = _start_recording(path, seed=9)
    _wait_for_file(proc, path, min_bytes=60_000)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    summary = mcap_to_lerobot(path, tmp_path / "ds", image_size=16, progress=False)
    assert summary.episodes >= 1
    assert np.isfinite(info(tmp_path / "ds")["success_rate"])
