"""A camera that is a video stream: any URL FFmpeg opens (RTSP, UDP MPEG-TS, HTTP, a file), via PyAV.

A MAVLink vehicle's camera is seldom on the MAVLink link: a companion computer or a
gimbal streams it (RTSP from an RTSP server, MPEG-TS over UDP from ``gst-launch`` or
``ffmpeg``, SITL's Gazebo camera over UDP). ``StreamCamera`` decodes such a stream on a
thread of its own, with FFmpeg's low-delay flags and no input buffering so a frame is
handed over as soon as it is decoded, and keeps the frames since the last ``take()``
stamped with their decode time on the wall clock (the clock of the vehicle's telemetry).
A stream that ends or fails is retried every ``reconnect_s``; the control loop never waits
for it.

:class:`RenderedCamera` is the same kind of camera for a vehicle without one: the QuadRoom view rendered
from the vehicle's reported pose at a fixed rate on its own thread, as a real camera streams. Rendering on
the control tick instead (about 25 ms a 960x720 frame, more on a loaded machine) was the tick's jitter.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

import av
import numpy as np

from mghdata.errors import VehicleError
from mghdata.quadroom.room import CameraSpec, RoomRenderer
from mghdata.vehicles.base import CameraFrame

log = logging.getLogger(__name__)

LOW_DELAY_OPTIONS = {"fflags": "nobuffer", "flags": "low_delay", "probesize": "32768", "analyzeduration": "0",
                     "rtsp_transport": "tcp", "timeout": "2000000"}
"""FFmpeg options for a live stream: no input buffering, a short probe; RTSP over TCP; a 2 s socket timeout."""


class BackgroundCamera:
    """Frames made on a thread of their own and kept until ``take()``, stamped on the wall clock (the clock of
    the vehicle's telemetry); subclasses make them in ``_run`` and hand each to ``_keep``."""

    def __init__(self, name: str, max_frames: int = 60) -> None:
        self.frames_made = 0
        self._frames: deque[CameraFrame] = deque(maxlen=max_frames)
        self._lock = threading.Lock()
        self._first = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def take(self, newest_only: bool = False) -> list[CameraFrame]:
        """The frames made since the last call (or only the newest of them), oldest first."""
        with self._lock:
            frames = list(self._frames)[-1:] if newest_only else list(self._frames)
            self._frames.clear()
        return frames

    def close(self) -> None:
        """Stop the camera's thread; safe to call twice."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)

    def __enter__(self) -> BackgroundCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        raise NotImplementedError

    def _keep(self, image: np.ndarray) -> None:
        with self._lock:
            self._frames.append(CameraFrame(time.time_ns(), image))
        self.frames_made += 1
        self._first.set()


class StreamCamera(BackgroundCamera):
    """Decodes ``url`` in the background; ``take()`` returns the frames since the last call."""

    def __init__(self, url: str, size: tuple[int, int] | None = None, first_frame_timeout_s: float = 5.0,
                 reconnect_s: float = 1.0, max_frames: int = 60) -> None:
        super().__init__("stream-camera", max_frames)
        self.url = url
        self.size = size
        """Resize frames to (width, height); ``None`` keeps the stream's size."""
        self.reconnect_s = reconnect_s
        self.decode_errors = 0
        self.connects = 0
        self._error = ""
        self._thread.start()
        if not self._first.wait(first_frame_timeout_s):
            self.close()
            why = f": {self._error}" if self._error else ""
            raise VehicleError(f"no video from the camera stream {url} in {first_frame_timeout_s:g} s{why}")

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._decode_until_the_end()
            except (av.error.FFmpegError, OSError) as exc:
                self._error = str(exc)
                log.warning("camera stream %s: %s", self.url, exc)
            if not self._stop.wait(self.reconnect_s):
                log.info("camera stream %s: reconnecting", self.url)

    def _decode_until_the_end(self) -> None:
        options = LOW_DELAY_OPTIONS if "://" in self.url else {}
        with av.open(self.url, options=options, timeout=2.0) as container:
            self.connects += 1
            stream = container.streams.video[0]
            stream.codec_context.flags |= av.codec.context.Flags.low_delay
            stream.thread_type = "NONE"  # frame threading would hold frames back
            for packet in container.demux(stream):
                if self._stop.is_set():
                    return
                try:
                    frames = packet.decode()
                except av.error.InvalidDataError:
                    self.decode_errors += 1  # e.g. joining mid-GOP: wait for the next keyframe
                    continue
                for frame in frames:
                    self._keep_decoded(frame)

    def _keep_decoded(self, frame: av.VideoFrame) -> None:
        if self.size is not None and (frame.width, frame.height) != self.size:
            frame = frame.reformat(width=self.size[0], height=self.size[1])
        self._keep(np.ascontiguousarray(frame.to_ndarray(format="rgb24")))


class RenderedCamera(BackgroundCamera):
    """The QuadRoom camera rendered at ``fps`` from ``pose()`` (position, body-to-world rotation; ``None`` while
    the vehicle has not reported one)."""

    def __init__(self, pose: Callable[[], tuple[np.ndarray, np.ndarray] | None], size: tuple[int, int],
                 fps: float, renderer: RoomRenderer | None = None) -> None:
        super().__init__("rendered-camera")
        self.pose, self.period = pose, 1.0 / fps
        self.spec = CameraSpec(*size)
        self.renderer = renderer or RoomRenderer()
        self._thread.start()

    def _run(self) -> None:
        next_frame = time.monotonic()
        while not self._stop.wait(max(0.0, next_frame - time.monotonic())):
            next_frame = max(next_frame + self.period, time.monotonic())  # behind: skip frames, do not rush
            pose = self.pose()
            if pose is not None:
                self._keep(self.renderer.render(self.spec, *pose))
