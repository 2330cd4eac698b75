"""DJI Tello / RoboMaster TT as a ``Vehicle``: the SDK 2.0 text protocol over UDP.

Commands go as text to the drone's port 8889 from one local port, which gets the
replies; the drone streams its state as text to our port 8890 at about 10 Hz and,
after ``streamon``, H.264 to our port 11111. The link is watched: no state for
``link_timeout_s`` makes ``observe()`` raise a :class:`VehicleError` (the recorder's
log is closed cleanly on the way out, and ``close()`` still tries to land).

Axes: the Tello reports in its body frame FRD (x forward, y right, z down), the
attitude as DJI angles (pitch nose-up, roll right-wing-down, yaw clockwise, degrees)
and the accelerometer's specific force in 0.001 g. ``Observation`` wants body FLU, so
velocity is ``(vgx, -vgy, -vgz) / 10`` m/s, attitude ``(roll, -pitch, -yaw)`` in
radians, and acceleration is the specific force turned to FLU less gravity seen
through the reported roll and pitch: a hover reads zero, as the simulator's IMU does.
All times are ``time.time_ns()``; the control tick is paced on the monotonic clock.
"""

from __future__ import annotations

import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

import av
import numpy as np

from mghdata.errors import LinkLostError, VehicleError
from mghdata.quadroom.quad import GRAVITY
from mghdata.quadroom.room import rotation_from_rpy
from mghdata.vehicles.base import VIDEO_KEY, CameraFrame, Observation, RealVehicle

STATE_FIELDS = ("pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph", "tof", "h", "bat", "baro", "time",
                "agx", "agy", "agz")
"""The SDK 2.0 state string's fields (a RoboMaster TT sends mission-pad fields too; they are ignored)."""
STATE_LIMIT = 1e6
"""Above any state field of a Tello (degrees, cm, cm/s, 0.001 g, °C, %, s of flight)."""
MAX_DATAGRAM = 1460
"""The largest UDP payload of the Tello's video stream."""
_NAL_START = re.compile(b"\x00\x00\x01(.)", re.DOTALL)
_IDR = 5
_MOVED_CM = 10      # a height change that shows a take-off or landing has begun
_AIRBORNE_CM = 50   # a take-off's least climb (the Tello hovers at ~80 cm)
_DOWN_CM = 5        # the height of a landed drone


@dataclass(frozen=True)
class TelloConfig:
    """Where the drone is and how patiently to talk to it (defaults: a Tello on its own Wi-Fi)."""

    host: str = "192.168.10.1"
    """The drone's address (the emulator's: 127.0.0.1)."""
    command_port: int = 8889
    """The drone's command port."""
    state_port: int = 8890
    """Our port that the drone sends its state to."""
    video_port: int = 11111
    """Our port that the drone sends H.264 to."""
    local_host: str = "0.0.0.0"
    """Our address to listen on (127.0.0.1 keeps an emulated flight off the network)."""
    video: bool = True
    """Ask for the camera stream (``streamon``) and decode it."""
    command_timeout_s: float = 1.0
    """Seconds to wait for the reply to a quick command or a read."""
    maneuver_timeout_s: float = 20.0
    """Seconds to wait for ``takeoff`` and ``land``, answered when done."""
    retries: int = 3
    """Tries of a quick command before the drone counts as unreachable."""
    maneuver_resend_s: float = 2.0
    """Seconds after which a ``takeoff`` or ``land`` that the state shows no effect of (lost) is sent again."""
    command_interval_s: float = 0.1
    """Least time between two commands that want a reply (the SDK drops commands sent faster)."""
    link_timeout_s: float = 1.0
    """Seconds without state after which the link counts as lost."""
    keepalive_s: float = 5.0
    """While flying with no command for this long, hover (``rc 0 0 0 0``) so the 15 s auto-land never fires."""
    control_rate_hz: float = 5.0


def parse_state(text: str) -> dict[str, float]:
    """The state string's numbers by field; ``ValueError`` for a packet that is not a whole one of plausible
    numbers (no field of a real one reaches ``STATE_LIMIT``: a larger number, which would overflow the
    observation's float32, is damage)."""
    items = dict(item.partition(":")[::2] for item in text.strip().split(";") if item)
    values = {name: float(items[name]) for name in STATE_FIELDS if name in items}
    if len(values) != len(STATE_FIELDS) or not all(abs(v) < STATE_LIMIT for v in values.values()):  # NaN too
        raise ValueError(f"not a Tello state packet: {text[:80]!r}")
    return values


def state_from_tello(fields: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Body FLU ``[vx, vy, vz, ax, ay, az]`` (m/s, m/s²) and ``[roll, pitch, yaw]`` (rad) of a state packet."""
    attitude = np.radians([fields["roll"], -fields["pitch"], -fields["yaw"]])
    velocity = np.array([fields["vgx"], -fields["vgy"], -fields["vgz"]]) / 10
    specific_force = np.array([fields["agx"], -fields["agy"], -fields["agz"]]) * GRAVITY / 1000
    gravity = rotation_from_rpy(attitude[0], attitude[1], 0.0).T @ np.array([0.0, 0.0, GRAVITY])
    return np.concatenate([velocity, specific_force - gravity]).astype(np.float32), attitude


def has_keyframe(access_unit: bytes) -> bool:
    """Whether an Annex-B access unit holds an IDR slice (decoding can start there)."""
    return any(m.group(1)[0] & 0x1F == _IDR for m in _NAL_START.finditer(access_unit))


class TelloVehicle(RealVehicle):
    """A Tello flown through its SDK; connecting (``command``, then ``streamon``) happens on construction.

    Episodes are flown back to back in the air: ``start_episode`` takes off only when
    on the ground and ``end_episode`` hovers; ``land()`` or ``close()`` bring it down.
    """

    name = "tello"

    def __init__(self, config: TelloConfig = TelloConfig()) -> None:
        self.config = config
        self.control_rate_hz = config.control_rate_hz
        self.address = (config.host, config.command_port)
        self.flying = False
        self.malformed_state_packets = 0
        self.foreign_datagrams = 0
        """State and video datagrams from any address but the Tello's, dropped: another host on the network must
        not feed the safety guard and the log."""
        self.video_decode_errors = 0
        self._stop = threading.Event()
        self._request_lock = threading.Lock()  # one command awaiting its reply at a time
        self._data_lock = threading.Lock()     # what the listener threads hand to observe()
        self._threads: list[threading.Thread] = []
        self._sockets: list[socket.socket] = []
        self._state: dict[str, float] | None = None
        self._state_at = -np.inf  # monotonic time of the newest state packet
        self._frames: deque[CameraFrame] = deque(maxlen=60)
        self._access_units: deque[tuple[int, bytes]] = deque(maxlen=600)  # 20 s at 30 fps between ticks at most
        self._last_sent = -np.inf
        self._last_command = time.monotonic()
        self._next_tick = time.monotonic()
        try:
            self._commands = self._bind(0, "commands")
            self._peer = self._connect(self._commands)
            self._start(self._listen_state, self._bind(config.state_port, "state"))
            self.sdk = self._expect_ok("command")
            if config.video:
                video = self._bind(config.video_port, "video")
                video.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)  # a keyframe is ~100 datagrams
                self._expect_ok("streamon")
                self._start(self._listen_video, video)
        except BaseException:
            self.close()
            raise

    # -- the Vehicle seam ------------------------------------------------------------------------------

    def start_episode(self, seed: int | None = None) -> Observation:
        """Take off if on the ground; the observation holds the newest decoded frame only.

        The frames decoded before the episode (a take-off's few seconds: ~40 at 30 fps) are
        dropped, their H.264 kept: handed over at once they would make the recorder's first
        tick hundreds of milliseconds long.
        """
        if not self.flying:
            self.flying = True  # before the reply: a take-off whose "ok" is lost must still be landed
            self._takeoff()
        with self._data_lock:
            while len(self._frames) > 1:
                self._frames.popleft()
        obs = self._observation()
        self._next_tick = time.monotonic()  # the episode's first tick
        return obs

    def command(self, action: np.ndarray) -> None:
        """Send ``rc`` (no reply) with each axis as a whole percent."""
        action = np.clip(np.asarray(action, dtype=float), -1, 1)
        if action.shape == (3,):
            action = np.append(action, 0.0)
        self._send("rc " + " ".join(str(round(100 * v)) for v in action))

    def observe(self) -> Observation:
        """The observation at the next control tick, a period after the last one on the monotonic clock.

        It never waits for a state packet or a frame: it takes the newest the listener threads
        have. A call that comes after its tick (the caller's work overran) returns at once and
        the ticks count on from there: rushing the next ones to catch up would only add short
        periods to the long one.
        """
        now = time.monotonic()
        self._next_tick = max(self._next_tick + 1 / self.control_rate_hz, now)
        if self._next_tick > now:
            time.sleep(self._next_tick - now)
        return self._observation()

    def end_episode(self) -> None:
        """Hover: the next episode starts in the air."""
        self.command(np.zeros(4))

    def land(self) -> None:
        """Stop, land, and wait until it is down (on a lost link, only a short while)."""
        self.command(np.zeros(4))
        lost = time.monotonic() - self._state_at > self.config.link_timeout_s
        self._maneuver("land", self.config.command_timeout_s if lost else self.config.maneuver_timeout_s,
                       begun=lambda start, now: start["h"] - now["h"] >= _MOVED_CM,
                       done=lambda start, now, begun: (now["h"] <= _DOWN_CM and now["vgz"] == 0
                                                       and (begun or start["h"] <= _DOWN_CM)))
        self.flying = False

    def _release(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join()
        for sock in self._sockets:
            sock.close()

    def describe(self) -> dict:
        return {**super().describe(), "tello": asdict(self.config), "sdk_reply": getattr(self, "sdk", None)}

    # -- commands --------------------------------------------------------------------------------------

    def query(self, what: str) -> str:
        """A read command's answer: ``query("battery")`` sends ``battery?``."""
        return self._request(f"{what}?")

    def _expect_ok(self, command: str, timeout: float | None = None, retries: int | None = None) -> str:
        reply = self._request(command, timeout, retries)
        if reply.lower() != "ok":
            raise VehicleError(f"the Tello at {self._where()} answered {command!r} with {reply!r}")
        return reply

    def _request(self, command: str, timeout: float | None = None, retries: int | None = None) -> str:
        """Send a command and wait for its reply, paced and retried as the SDK needs."""
        timeout = self.config.command_timeout_s if timeout is None else timeout
        retries = self.config.retries if retries is None else retries
        with self._request_lock:
            for _ in range(retries):
                self._send_paced(command)
                reply = self._reply(timeout)
                if reply is not None:
                    return reply
        raise VehicleError(f"the Tello at {self._where()} did not answer {command!r} "
                           f"({retries} tries, {timeout:g} s each): is this machine on its Wi-Fi?")

    def _takeoff(self) -> None:
        self._maneuver("takeoff", self.config.maneuver_timeout_s,
                       begun=lambda start, now: now["h"] - start["h"] >= _MOVED_CM,
                       done=lambda start, now, begun: now["h"] - start["h"] >= _AIRBORNE_CM and now["vgz"] == 0)

    def _maneuver(self, command: str, timeout: float, begun: Callable[[dict, dict], bool],
                  done: Callable[[dict, dict, bool], bool]) -> None:
        """Send ``takeoff`` or ``land`` and wait until it is over, through lost datagrams.

        The drone answers ``ok`` when the manoeuvre is over. ``begun(start, now)`` and
        ``done(start, now, begun)`` judge it from the state packets (the height and vertical
        speed, against those when the command went): a command that shows no effect within
        ``maneuver_resend_s`` counts as lost and is sent again, and a manoeuvre the state shows
        done needs no ``ok`` (it may be lost). An error to the first try is final unless the
        state shows it done (landing a drone that is down); an error to a resend can mean that
        an earlier try is under way, so it is waited out.
        """
        deadline = time.monotonic() + timeout
        start, tries, sent, started, answers = self._fresh_state(), 0, -np.inf, False, []
        with self._request_lock:
            while time.monotonic() < deadline:
                now = self._fresh_state()
                if start is not None and now is not None and tries:
                    started = started or begun(start, now)
                    if done(start, now, started):
                        return
                if not started and time.monotonic() - sent >= self.config.maneuver_resend_s:
                    self._send_paced(command)
                    tries, sent = tries + 1, time.monotonic()
                reply = self._reply(min(0.05, max(1e-3, deadline - time.monotonic())))  # 0 would not block
                if reply is None:
                    continue
                if reply.lower() == "ok":
                    return
                now = self._fresh_state()
                if start is not None and now is not None and done(start, now, started or begun(start, now)):
                    return
                if tries == 1 and not started:
                    raise VehicleError(f"the Tello at {self._where()} answered {command!r} with {reply!r}")
                answers.append(reply)
        heard = f"; it answered {', '.join(map(repr, answers))}" if answers else ""
        raise VehicleError(f"the Tello at {self._where()} did not finish {command!r} in {timeout:g} s "
                           f"({tries} tries{heard}): is this machine on its Wi-Fi?")

    def _fresh_state(self) -> dict[str, float] | None:
        """The newest state packet, or None where there is none younger than ``link_timeout_s``."""
        with self._data_lock:
            fresh = time.monotonic() - self._state_at <= self.config.link_timeout_s
            return self._state if fresh else None

    def _send_paced(self, command: str) -> None:
        """Send a command that wants a reply: paced after the last one, late replies dropped first."""
        time.sleep(max(0.0, self._last_sent + self.config.command_interval_s - time.monotonic()))
        self._drain()
        self._send(command)

    def _reply(self, timeout: float) -> str | None:
        """The next reply, or None where none comes within ``timeout`` seconds."""
        self._commands.settimeout(timeout)
        try:
            return self._commands.recv(2048).decode("utf-8", "replace").strip()
        except (TimeoutError, ConnectionRefusedError):  # refused: nothing listens there (yet)
            return None

    def _send(self, command: str) -> None:
        self._commands.send(command.encode())
        self._last_sent = self._last_command = time.monotonic()

    def _drain(self) -> None:
        """Drop replies that came after their command gave up, so they answer no later command."""
        self._commands.setblocking(False)
        try:
            while True:
                self._commands.recv(2048)
        except (BlockingIOError, ConnectionRefusedError):
            pass
        finally:
            self._commands.setblocking(True)

    def _where(self) -> str:
        return f"{self.config.host}:{self.config.command_port}"

    # -- listeners ------------------------------------------------------------------------------------

    def _bind(self, port: int, what: str) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.config.local_host, port))
        except OSError as exc:
            sock.close()
            raise VehicleError(f"cannot listen on {self.config.local_host}:{port} for the Tello's {what}: "
                               f"{exc.strerror}") from None
        self._sockets.append(sock)
        return sock

    def _connect(self, sock: socket.socket) -> str:
        """Connect the command socket to the Tello, so that only its replies reach it; its IP address, which the
        state and video listeners accept datagrams from."""
        try:
            sock.connect(self.address)
        except OSError as exc:  # socket.gaierror included: a host name that does not resolve
            raise VehicleError(f"cannot reach the Tello at {self._where()}: {exc.strerror or exc}") from None
        return sock.getpeername()[0]

    def _from_the_tello(self, source: tuple[str, int]) -> bool:
        if source[0] == self._peer:
            return True
        self.foreign_datagrams += 1
        return False

    def _start(self, target: object, sock: socket.socket) -> None:
        sock.settimeout(0.1)  # the listeners look at the stop flag this often
        thread = threading.Thread(target=target, args=(sock,), name=f"tello-{target.__name__}", daemon=True)
        self._threads.append(thread)
        thread.start()

    def _listen_state(self, sock: socket.socket) -> None:
        """Parse state packets (a malformed one is counted and skipped) and keep the drone from auto-landing."""
        while not self._stop.is_set():
            try:
                packet, source = sock.recvfrom(4096)
                if self._from_the_tello(source):
                    fields = parse_state(packet.decode("ascii"))
                    with self._data_lock:
                        self._state, self._state_at = fields, time.monotonic()
            except TimeoutError:
                pass
            except (UnicodeDecodeError, ValueError):
                self.malformed_state_packets += 1
            if self.flying and time.monotonic() - self._last_command > self.config.keepalive_s:
                self._send("rc 0 0 0 0")

    def _listen_video(self, sock: socket.socket) -> None:
        """Reassemble access units, keep them raw, and decode from the first keyframe on."""
        decoder = av.CodecContext.create("h264", "r")
        decoder.flags |= av.codec.context.Flags.low_delay
        started = False  # before an IDR the decoder only complains of a missing PPS
        while not self._stop.is_set():
            try:
                datagram, source = sock.recvfrom(65536)
            except TimeoutError:
                continue
            if not self._from_the_tello(source):
                continue
            packets = decoder.parse(datagram)
            for packet in packets:
                access_unit, now = bytes(packet), time.time_ns()
                with self._data_lock:
                    self._access_units.append((now, access_unit))
                started = started or has_keyframe(access_unit)
                if not started:
                    continue
                try:
                    images = [frame.to_ndarray(format="rgb24") for frame in decoder.decode(packet)]
                except av.error.FFmpegError:
                    self.video_decode_errors += 1
                    continue
                with self._data_lock:
                    self._frames.extend(CameraFrame(now, image) for image in images)

    def _observation(self) -> Observation:
        with self._data_lock:
            fields, age = self._state, time.monotonic() - self._state_at
            frames, self._frames = list(self._frames), deque(maxlen=self._frames.maxlen)
            units, self._access_units = list(self._access_units), deque(maxlen=self._access_units.maxlen)
        if fields is None or age > self.config.link_timeout_s:
            raise LinkLostError(f"lost the link to the Tello at {self._where()}: no state on port "
                               f"{self.config.state_port} for {min(age, 1e9):.1f} s")
        state, attitude = state_from_tello(fields)
        extras = {
            "battery_pct": fields["bat"], "height_m": fields["h"] / 100, "tof_m": fields["tof"] / 100,
            "baro_m": fields["baro"], "temp_low_c": fields["templ"], "temp_high_c": fields["temph"],
            "flight_time_s": fields["time"], "malformed_state_packets": self.malformed_state_packets,
        }
        if self.config.video:
            extras.update(video_decode_errors=self.video_decode_errors, **{VIDEO_KEY: units})
        return Observation(time.time_ns(), frames, state, attitude=attitude, extras=extras)
