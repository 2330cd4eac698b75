"""Recording: budgets, determinism, interruption at random points (SIGINT, SIGTERM, kill -9), and the log's thread
(order, whole observations, the frame backlog, flushing on close)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.info import info
from dataset_tools.recover import recover
from dataset_tools.validate import validate
from mghdata.errors import BadArgumentError, LinkLostError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_CAMERA, TOPIC_DETECTION, TOPIC_EPISODE, TOPIC_STATE
from mghdata.log.writer import FlightLogWriter
from mghdata.quadroom.pilots import ExpertPilot, RandomPilot
from mghdata.quadroom.room import CameraSpec
from mghdata.recorder import RECORDER_METADATA, QueuedLog, RecordBudget, Recorder, record
from mghdata.vehicles.base import CameraFrame, Observation
from mghdata.vehicles.sim import SimConfig, SimQuad


def _vehicle(fps: float = 5.0) -> SimQuad:
    return SimQuad(SimConfig(camera=CameraSpec(64, 48), camera_fps=fps))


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


def _start_recording(path: Path, seed: int, fps: str = "5") -> subprocess.Popen:
    cmd = [sys.executable, "-m", "mghdata.cli", "record", "--samples", "1000000", "--seed", str(seed),
           "--camera-size", "64x48", "--camera-fps", fps, "-o", str(path)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "200"})


def _wait_for_file(proc: subprocess.Popen, path: Path, min_bytes: int = 20_000) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= min_bytes:
            return
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    proc.kill()  # not left recording for ever
    raise AssertionError(f"the recording never started: {proc.communicate()[1][-2000:]}")


@pytest.mark.parametrize("sig,delay,fps", [(signal.SIGINT, 0.3, "5"), (signal.SIGINT, 1.7, "5"),
                                           (signal.SIGTERM, 0.9, "5"), (signal.SIGINT, 0.9, "15")])
def test_signal_closes_the_log_with_nothing_lost(tmp_path: Path, sig: int, delay: float, fps: str) -> None:
    path = tmp_path / "flight.mcap"
    proc = _start_recording(path, seed=7, fps=fps)  # at 15 fps two frames a tick wait for the log's thread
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


def _metadata(path: Path) -> dict[str, str]:
    reader = FlightLogReader(path)
    for _ in reader.messages():
        pass
    return reader.metadata[RECORDER_METADATA]


def test_the_log_thread_writes_what_an_inline_recorder_writes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    writers: set[str] = set()
    add = FlightLogWriter._add

    def spy(self: FlightLogWriter, *args: object) -> None:
        writers.add(threading.current_thread().name)
        add(self, *args)

    monkeypatch.setattr(FlightLogWriter, "_add", spy)
    budget = RecordBudget(episodes=2)  # 3 frames a tick: two are encoded on the log's thread
    summary = record(_vehicle(15.0), ExpertPilot(), tmp_path / "q.mcap", budget, seed=3, progress=False)
    assert writers == {"mghdata-log"}  # the MCAP writer is not thread-safe: one thread makes every write
    writers.clear()
    record(_vehicle(15.0), ExpertPilot(), tmp_path / "i.mcap", budget, seed=3, progress=False, backlog=0)
    assert writers == {threading.current_thread().name}
    queued = _messages(tmp_path / "q.mcap")
    assert queued == _messages(tmp_path / "i.mcap")  # same messages, same file order
    latest_frame = None
    for topic, t, _ in queued:  # each observation's latest frame comes before its state and label
        if topic == TOPIC_CAMERA:
            latest_frame = t
        elif topic in (TOPIC_STATE, TOPIC_DETECTION):
            assert latest_frame == t
    frames = sum(topic == TOPIC_CAMERA for topic, _, _ in queued)
    assert summary.frames_dropped == 0 and frames == 3 * summary.samples + summary.episodes  # 1 frame at a start
    assert _metadata(tmp_path / "q.mcap") == {"frames_logged": str(frames), "frames_dropped": "0",
                                             "frame_backlog": "30"}


def _observation(step: int, frames: int = 3) -> Observation:
    """A tick of ``frames`` noise frames (no target in sight), the last at the tick's time."""
    t = 1_000_000_000 + step * 200_000_000
    rng = np.random.default_rng(step)
    images = [CameraFrame(t - (frames - 1 - i) * 66_000_000, rng.integers(0, 255, (48, 64, 3), np.uint8))
              for i in range(frames)]
    return Observation(t, images, np.zeros(6, np.float32))


def _hold(queue: QueuedLog) -> tuple[threading.Event, threading.Event]:
    """Keep the log's thread in one write until ``release`` is set, as a starved encoder or a stalled disk would;
    ``held`` is set while it waits there."""
    held, release = threading.Event(), threading.Event()

    def wait() -> None:
        held.set()
        release.wait(60)
        held.clear()

    queue.submit([wait])
    assert held.wait(60)
    return held, release


def test_a_full_backlog_drops_the_oldest_unlabelled_frames_and_keeps_every_observation_whole(tmp_path: Path) -> None:
    path = tmp_path / "drop.mcap"
    with FlightLogWriter(path, {"source": "test"}) as log:
        recorder = Recorder(log, backlog=6, drop=True)
        held, release = _hold(recorder.queue)
        for step in range(4):  # 12 frames against a backlog of 6, the log's thread stuck
            recorder.observation(_observation(step), episode=0, step=step)
        assert held.is_set()  # the control thread never waited for the log's thread
        release.set()
        recorder.close()
    assert recorder.queue.frames_dropped == 6
    messages = _messages(path)
    frames = [t for topic, t, _ in messages if topic == TOPIC_CAMERA]
    ticks = [_observation(step) for step in range(4)]
    # Every tick's labelled frame, and of the raw ones only the newest that fitted.
    assert frames == [obs.timestamp_ns for obs in ticks[:3]] + [f.timestamp_ns for f in ticks[3].frames]
    assert [t for topic, t, _ in messages if topic == TOPIC_STATE] == [obs.timestamp_ns for obs in ticks]
    assert [t for topic, t, _ in messages if topic == TOPIC_DETECTION] == [obs.timestamp_ns for obs in ticks]
    assert _metadata(path)["frames_dropped"] == "6"


def test_on_simulated_time_a_full_backlog_waits_for_the_log_thread_and_drops_nothing(tmp_path: Path) -> None:
    path = tmp_path / "wait.mcap"
    with FlightLogWriter(path, {"source": "test"}) as log:
        recorder = Recorder(log, backlog=2, drop=False)
        held, release = _hold(recorder.queue)
        threading.Timer(0.2, release.set).start()
        for step in range(3):
            recorder.observation(_observation(step), episode=0, step=step)
        assert release.is_set()  # it got past the backlog only once the log's thread was let go
        recorder.close()
    assert recorder.queue.frames_dropped == 0
    assert sum(topic == TOPIC_CAMERA for topic, _, _ in _messages(path)) == 9


def test_close_makes_every_queued_write_even_through_a_second_ctrl_c(tmp_path: Path) -> None:
    path = tmp_path / "closing.mcap"
    with FlightLogWriter(path, {"source": "test"}) as log:
        recorder = Recorder(log, backlog=30, drop=False)
        held, release = _hold(recorder.queue)
        for step in range(5):
            recorder.observation(_observation(step), episode=0, step=step)

        def ctrl_c_while_closing() -> None:
            while not recorder.queue._closing:
                time.sleep(0.01)
            time.sleep(0.2)  # the main thread is now waiting in close
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            release.set()

        threading.Thread(target=ctrl_c_while_closing).start()
        with pytest.raises(KeyboardInterrupt):
            recorder.close()  # raised only after the log's thread has made every write
    messages = _messages(path)
    assert sum(topic == TOPIC_CAMERA for topic, _, _ in messages) == 15
    assert [t for topic, t, _ in messages if topic == TOPIC_DETECTION] == [_observation(s).timestamp_ns
                                                                          for s in range(5)]


def test_a_failure_on_the_log_thread_is_raised_on_the_control_thread(tmp_path: Path) -> None:
    with FlightLogWriter(tmp_path / "fail.mcap", {"source": "test"}) as log:
        queue = QueuedLog(log, backlog=4)
        queue.submit([lambda: 1 / 0])
        with pytest.raises(ZeroDivisionError):
            queue.close()
        with pytest.raises(RuntimeError, match="closed"):
            queue.submit([])
    with pytest.raises(BadArgumentError):
        QueuedLog(log, backlog=-1)


class _FailingQuad(SimQuad):
    """Loses its link after ``ticks`` observations."""

    def __init__(self, ticks: int) -> None:
        super().__init__(SimConfig(camera=CameraSpec(64, 48), camera_fps=15.0))
        self.ticks = ticks

    def observe(self) -> Observation:
        self.ticks -= 1
        if self.ticks < 0:
            raise LinkLostError("the test's link is gone")
        return super().observe()


def test_a_vehicle_failure_mid_recording_leaves_what_an_inline_recorder_leaves(tmp_path: Path) -> None:
    for name, backlog in (("q", 30), ("i", 0)):
        with pytest.raises(LinkLostError):
            record(_FailingQuad(37), RandomPilot(), tmp_path / f"{name}.mcap", RecordBudget(samples=100), seed=2,
                   progress=False, backlog=backlog)
    assert validate(tmp_path / "q.mcap") == []
    queued = _messages(tmp_path / "q.mcap")
    assert queued == _messages(tmp_path / "i.mcap")
    starts = sum(topic == TOPIC_EPISODE and b'"start"' in data for topic, _, data in queued)
    assert sum(topic == TOPIC_STATE for topic, _, _ in queued) == 37 + starts  # every observation made
