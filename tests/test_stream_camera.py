"""A camera that is a video stream: H.264 in MPEG-TS over real UDP on loopback, encoded and decoded by PyAV."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import av
import numpy as np
import pytest

from mghdata.errors import VehicleError
from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig
from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle
from mghdata.vehicles.stream_camera import StreamCamera

FPS = 30


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def stream() -> Iterator[str]:
    """A 160x120 H.264 stream at 30 fps (a white bar sweeping right, a keyframe every 0.5 s) to a UDP port."""
    port, stop = _free_udp_port(), threading.Event()

    def send() -> None:
        with av.open(f"udp://127.0.0.1:{port}?pkt_size=1316", "w", format="mpegts") as out:
            video = out.add_stream("libx264", rate=FPS, options={"tune": "zerolatency", "preset": "ultrafast",
                                                                  "g": "15"})
            video.width, video.height, video.pix_fmt = 160, 120, "yuv420p"
            start, i = time.monotonic(), 0
            while not stop.is_set():
                image = np.zeros((120, 160, 3), np.uint8)
                image[:, (4 * i) % 150:(4 * i) % 150 + 10] = 255
                frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                frame.pts = i
                for packet in video.encode(frame):
                    out.mux(packet)
                i += 1
                time.sleep(max(0.0, start + i / FPS - time.monotonic()))

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    yield f"udp://127.0.0.1:{port}"
    stop.set()
    sender.join(timeout=5)


def test_frames_arrive_live_resized_and_in_order(stream: str) -> None:
    with StreamCamera(stream, size=(80, 60)) as camera:
        camera.take()
        time.sleep(1.0)
        frames = camera.take()
    assert 0.7 * FPS <= len(frames) <= 1.2 * FPS  # live: about a second's worth, not a backlog
    assert all(f.image.shape == (60, 80, 3) and f.image.dtype == np.uint8 for f in frames)
    stamps = [f.timestamp_ns for f in frames]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time_ns()) < 0.5e9  # on the wall clock
    bars = [int(np.argmax(f.image[30, :, 0])) for f in frames]
    assert sum(b > a for a, b in zip(bars, bars[1:])) >= len(bars) // 2  # the bar moves on between frames


def test_newest_only_drops_the_backlog(stream: str) -> None:
    with StreamCamera(stream) as camera:
        time.sleep(0.5)
        assert len(camera.take(newest_only=True)) == 1
        assert len(camera.take()) <= 2


def test_no_stream_is_an_error_naming_the_url() -> None:
    url = f"udp://127.0.0.1:{_free_udp_port()}"
    with pytest.raises(VehicleError, match=f"no video from the camera stream {url} in 1 s"):
        StreamCamera(url, first_frame_timeout_s=1.0)


def test_a_mavlink_vehicle_logs_the_stream_as_its_camera(stream: str) -> None:
    with MavlinkEmulator(MavlinkEmulatorConfig(port=0, seed=0)) as emu:
        with MavlinkVehicle(MavlinkConfig(url=emu.url, camera=stream, camera_size=(80, 60))) as craft:
            obs = craft.start_episode()
            assert len(obs.frames) <= 1  # the take-off's backlog is not handed over
            counts = []
            for _ in range(5):
                craft.command(np.zeros(4))
                obs = craft.observe()
                counts.append(len(obs.frames))
            assert all(f.image.shape == (60, 80, 3) for f in obs.frames)
    assert 4 <= np.median(counts) <= 8  # 30 fps over 0.2 s ticks
