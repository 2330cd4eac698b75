"""A Tello on loopback: the SDK 2.0 text protocol, state and H.264 video, flown by the QuadRoom simulator.

It answers what a Tello answers (``ok``, ``error ...``, the values of reads), applies
``rc`` through the SimQuad's dynamics, streams the state string at 10 Hz to the
client's state port, and after ``streamon`` the SimQuad camera as low-latency H.264
split into datagrams of at most 1460 bytes. Like the real one it takes no command
before ``command``, and lands by itself 15 s after the last one. Faults for tests:
``loss`` drops datagrams either way (seeded: each of commands, replies, state and
video draws from its own generator, so one stream's losses do not hang on another's
timing), ``latency_s`` delays what it sends, ``drop_after_s`` goes silent (answers and
sends nothing) that long after ``start()``, and ``video_stall_after_s`` stops the
video alone (state and replies go on) for ``video_stall_for_s``.
"""

from __future__ import annotations

import heapq
import random
import socket
import threading
import time
from dataclasses import dataclass
from fractions import Fraction

import av
import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.quadroom.quad import GRAVITY
from mghdata.quadroom.room import CameraSpec, rotation_from_rpy
from mghdata.vehicles.sim import SimConfig, SimQuad
from mghdata.vehicles.tello import MAX_DATAGRAM

_TICK_S = 0.01        # the physics step and the command socket's poll
_CLIMB = 0.8          # throttle of take-off and landing
_BARO_BASE_M = 100.0  # the room's altitude above sea level, for the barometer


@dataclass(frozen=True)
class TelloEmulatorConfig:
    """Where the emulator listens, what it sends where, and its faults."""

    host: str = "127.0.0.1"
    command_port: int = 8889
    """Port of the SDK commands (0: any free one, see ``TelloEmulator.command_port``)."""
    state_port: int = 8890
    """The client's state port."""
    video_port: int = 11111
    """The client's video port."""
    camera_size: tuple[int, int] = (960, 720)
    video_fps: float = 30.0
    state_rate_hz: float = 10.0
    loss: float = 0.0
    """Probability of dropping each datagram, received or sent."""
    latency_s: float = 0.0
    """Delay of everything sent."""
    drop_after_s: float | None = None
    """Go silent this many seconds after ``start()`` (a lost link)."""
    video_stall_after_s: float | None = None
    """Stop sending video this many seconds after ``start()``; state and command replies go on."""
    video_stall_for_s: float | None = None
    """How long the video stall lasts (None: for good). The camera keeps encoding meanwhile, so the stream
    resumes mid-GOP, as after a Wi-Fi dropout: decodable again from the next keyframe at the latest."""
    auto_land_s: float = 15.0
    """Land after this long without a command, as the Tello does."""
    takeoff_height_m: float = 0.8
    battery_drain_pct_per_min: float = 7.0
    """About a Tello's 13 minutes of flight."""
    seed: int | None = None


class TelloEmulator:
    """The emulated drone; ``start()``/``stop()`` or a ``with`` block run it in background threads."""

    def __init__(self, config: TelloEmulatorConfig = TelloEmulatorConfig()) -> None:
        self.config = config
        width, height = config.camera_size
        self.sim = SimQuad(SimConfig(camera=CameraSpec(width, height)))
        self.sim.rng = self.sim.dynamics.rng = np.random.default_rng(config.seed)
        self._loss = {channel: random.Random(None if config.seed is None else f"{config.seed}:{channel}")
                      for channel in ("command", "reply", "state", "video")}
        self._lock = threading.Lock()   # the dynamics, and the outbox of delayed datagrams
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._outbox: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._sent = 0
        self._sock: socket.socket | None = None
        self._client: str | None = None   # the client's address, known from its `command`
        self.flying = False
        self.streaming = False
        self.commands_received = 0
        self.datagrams_lost = 0           # to the loss fault, either way
        self.video_units_withheld = 0     # access units encoded during a video stall and not sent
        self._maneuver: tuple[str, tuple[str, int] | None] | None = None  # (takeoff | land, who awaits "ok")
        self._started = self._last_command = time.monotonic()
        self._flight_s = 0.0
        self._battery = 100.0
        self.sim.dynamics.reset(np.array([0.5, 0.0, self._ground()]), 0.0)

    # -- lifecycle -----------------------------------------------------------------------------------

    def start(self) -> TelloEmulator:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((self.config.host, self.config.command_port))
        except OSError as exc:
            self._sock.close()
            raise BadArgumentError(f"cannot listen on {self.config.host}:{self.config.command_port}: "
                                   f"{exc.strerror}") from None
        self._sock.settimeout(_TICK_S)
        self._started = time.monotonic()
        for target in (self._serve, self._stream):
            thread = threading.Thread(target=target, name=f"tello-emulator-{target.__name__}", daemon=True)
            self._threads.append(thread)
            thread.start()
        return self

    def stop(self) -> None:
        """Stop the threads and close the socket; safe to call twice."""
        self._stop.set()
        for thread in self._threads:
            thread.join()
        self._threads.clear()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @property
    def command_port(self) -> int:
        """The bound command port (the one chosen when configured as 0)."""
        return self._sock.getsockname()[1]

    def __enter__(self) -> TelloEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the SDK -------------------------------------------------------------------------------------

    def _serve(self) -> None:
        """Take commands, fly the simulator, send the state; every ``_TICK_S``."""
        period = 1 / self.config.state_rate_hz
        last, next_state = time.monotonic(), time.monotonic()
        while not self._stop.is_set():
            try:
                data, sender = self._sock.recvfrom(2048)
                if self._silent():
                    pass
                elif self._lost("command"):
                    self.datagrams_lost += 1
                else:
                    self._handle(data.decode("utf-8", "replace").strip(), sender)
            except TimeoutError:
                pass
            now = time.monotonic()
            self._fly(now - last)
            last = now
            if self._client is not None and now >= next_state:
                next_state = max(next_state + period, now - period)
                self._send(self.state_string().encode(), (self._client, self.config.state_port))
            self._flush(now)

    def _handle(self, text: str, sender: tuple[str, int]) -> None:
        if not text or self._client is None and text != "command":
            return  # a Tello says nothing before it enters SDK mode
        self._client, self._last_command = sender[0], time.monotonic()
        self.commands_received += 1
        word, *args = text.split()
        if word == "rc":
            self._rc(args)
            return
        reply = self._answer(word)
        if reply is not None:
            self._send(reply.encode(), sender)
        elif word in ("takeoff", "land"):
            self._maneuver = (word, sender)  # answered when done

    def _answer(self, word: str) -> str | None:
        """The reply to a command, or None where it comes later (take-off and landing)."""
        if word in ("streamon", "streamoff"):
            self.streaming = word == "streamon"
        if word in ("command", "speed", "streamon", "streamoff"):
            return "ok"
        if word == "takeoff":
            if self.flying:
                return "error Motor already on"
            self.flying = True
            return None
        if word == "land":
            return None if self.flying and self._maneuver is None else "error Not flying"
        if word == "emergency":
            with self._lock:
                self.flying, self._maneuver = False, None
                self.sim.dynamics.reset(self._grounded_position(), self.sim.dynamics.yaw)
            return "ok"
        reads = {"battery?": f"{int(self._battery)}", "speed?": "100.0", "time?": f"{int(self._flight_s)}s",
                 "sdk?": "20", "sn?": "0TQEMULATOR0001", "wifi?": "90"}
        return reads.get(word, f"unknown command: {word}")

    def _rc(self, args: list[str]) -> None:
        """Apply ``rc a b c d``; a malformed one is ignored (rc is never answered). The range is checked on the
        ints: a 400-digit one is no float."""
        try:
            values = [int(a) for a in args]
        except ValueError:
            return
        if len(values) == 4 and all(abs(v) <= 100 for v in values) and self.flying and self._maneuver is None:
            with self._lock:
                self.sim.dynamics.command = np.array(values, dtype=float) / 100

    # -- the flight ----------------------------------------------------------------------------------

    def _ground(self) -> float:
        return self.sim.config.quad.radius

    def _grounded_position(self) -> np.ndarray:
        x, y, _ = self.sim.dynamics.position
        return np.array([x, y, self._ground()])

    def _fly(self, dt: float) -> None:
        """Advance the dynamics while airborne; finish manoeuvres; auto-land; drain the battery."""
        if not self.flying:
            return
        now = time.monotonic()
        if self._maneuver is None and now - self._last_command > self.config.auto_land_s:
            self._maneuver = ("land", None)
        d = self.sim.dynamics
        with self._lock:
            if self._maneuver is not None:
                d.command = np.array([0.0, 0.0, _CLIMB if self._maneuver[0] == "takeoff" else -_CLIMB, 0.0])
            d.advance(dt)
            room, r = self.sim.config.room, self.sim.config.quad.radius  # the walls stop it
            d.position = np.clip(d.position, [r, -room.width / 2 + r, r],
                                 [room.length - r, room.width / 2 - r, room.height - r])
        self._flight_s += dt
        self._battery = max(0.0, self._battery - self.config.battery_drain_pct_per_min * dt / 60)
        if self._maneuver is None:
            return
        kind, waiter = self._maneuver
        done = (d.position[2] >= self.config.takeoff_height_m if kind == "takeoff"
                else d.position[2] <= self._ground() + 1e-3)
        if done:
            with self._lock:
                if kind == "land":
                    self.flying = False
                    d.reset(self._grounded_position(), d.yaw)
                d.command = np.zeros(4)
            self._maneuver = None
            if waiter is not None:
                self._send(b"ok", waiter)

    def state_string(self) -> str:
        """The SDK 2.0 state packet of the simulator now, in the Tello's axes (see ``mghdata.vehicles.tello``)."""
        d = self.sim.dynamics
        with self._lock:
            imu = d.imu().astype(float) if self.flying else np.zeros(6)
            roll, pitch, yaw = d.attitude()
            z = float(d.position[2])
        force = imu[3:] + rotation_from_rpy(roll, pitch, 0.0).T @ np.array([0.0, 0.0, GRAVITY])
        ag = np.array([force[0], -force[1], -force[2]]) * 1000 / GRAVITY
        vg = np.round(np.array([imu[0], -imu[1], -imu[2]]) * 10).astype(int)
        yaw_deg = (-np.degrees(yaw) + 180) % 360 - 180
        return (f"pitch:{round(-np.degrees(pitch))};roll:{round(np.degrees(roll))};yaw:{round(yaw_deg)};"
                f"vgx:{vg[0]};vgy:{vg[1]};vgz:{vg[2]};templ:60;temph:63;tof:{round(z * 100)};"
                f"h:{round((z - self._ground()) * 100)};bat:{int(self._battery)};baro:{_BARO_BASE_M + z:.2f};"
                f"time:{int(self._flight_s)};agx:{ag[0]:.2f};agy:{ag[1]:.2f};agz:{ag[2]:.2f};\r\n")

    # -- video ---------------------------------------------------------------------------------------

    def _stream(self) -> None:
        """Render, encode and send the camera while streaming; a fresh encoder (so an IDR) at each ``streamon``."""
        period, encoder, pts = 1 / self.config.video_fps, None, 0
        next_frame = time.monotonic()
        while not self._stop.wait(max(0.0, next_frame - time.monotonic())):
            next_frame = max(next_frame + period, time.monotonic() - period)
            if not self.streaming or self._client is None:
                encoder = None
                continue
            if encoder is None:
                encoder, pts = self._encoder(), 0
            with self._lock:
                position, rotation = self.sim.dynamics.position.copy(), self.sim.dynamics.rotation()
            image = self.sim.renderer.render(self.sim.config.camera, position, rotation)
            frame = av.VideoFrame.from_ndarray(image, format="rgb24").reformat(format="yuv420p")
            frame.pts, pts = pts, pts + 1
            for packet in encoder.encode(frame):
                access_unit = bytes(packet)
                if self.video_stalled:
                    self.video_units_withheld += 1
                    continue
                for start in range(0, len(access_unit), MAX_DATAGRAM):
                    self._send(access_unit[start:start + MAX_DATAGRAM], (self._client, self.config.video_port))

    def _encoder(self) -> av.VideoCodecContext:
        """libx264 for low latency: no B-frames, a keyframe (with SPS and PPS) every second."""
        fps = round(self.config.video_fps)
        encoder = av.CodecContext.create("libx264", "w")
        encoder.width, encoder.height = self.config.camera_size
        encoder.pix_fmt, encoder.time_base, encoder.framerate = "yuv420p", Fraction(1, fps), Fraction(fps)
        encoder.options = {"tune": "zerolatency", "preset": "ultrafast",
                           "x264-params": f"keyint={fps}:min-keyint={fps}:scenecut=0:repeat-headers=1"}
        return encoder

    # -- the wire ------------------------------------------------------------------------------------

    def _silent(self) -> bool:
        after = self.config.drop_after_s
        return after is not None and time.monotonic() - self._started >= after

    @property
    def video_stalled(self) -> bool:
        """Whether the video stall fault holds the stream back now."""
        after, length = self.config.video_stall_after_s, self.config.video_stall_for_s
        if after is None:
            return False
        elapsed = time.monotonic() - self._started
        return elapsed >= after and (length is None or elapsed < after + length)

    def _lost(self, channel: str) -> bool:
        return self.config.loss > 0 and self._loss[channel].random() < self.config.loss

    def _send(self, data: bytes, address: tuple[str, int]) -> None:
        """Send now or after the latency, unless lost or silent."""
        channel = ("state" if address[1] == self.config.state_port else
                   "video" if address[1] == self.config.video_port else "reply")
        with self._lock:
            if self._silent():
                return
            if self._lost(channel):
                self.datagrams_lost += 1
                return
            if self.config.latency_s <= 0:
                self._sock.sendto(data, address)
                return
            self._sent += 1
            heapq.heappush(self._outbox, (time.monotonic() + self.config.latency_s, self._sent, data, address))

    def _flush(self, now: float) -> None:
        with self._lock:
            while self._outbox and self._outbox[0][0] <= now:
                _, _, data, address = heapq.heappop(self._outbox)
                if not self._silent():
                    self._sock.sendto(data, address)
