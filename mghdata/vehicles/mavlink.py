"""A MAVLink autopilot (ArduPilot, PX4; SITL or real) as a ``Vehicle``, through pymavlink.

Any pymavlink connection string works (``tcp:127.0.0.1:5760`` for ArduPilot SITL,
``udpin:0.0.0.0:14540`` for PX4 SITL, ``/dev/ttyACM0`` for a serial link). We speak
MAVLink 2 as a ground station (system 255, component 190) with 1 Hz heartbeats,
lock onto the first vehicle that sends a HEARTBEAT, and ask for the telemetry we use
with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (an autopilot sends nothing else unasked).
One reader thread keeps the latest of each message; nothing from the vehicle for
``link_timeout_s`` makes ``observe()`` raise a :class:`VehicleError` (any message counts:
the telemetry flows at 10 Hz, a HEARTBEAT only at 1 Hz, which a 1 s limit would cut too fine).

Sticks are velocity set-points on both autopilots: ``SET_POSITION_TARGET_LOCAL_NED``
in ``MAV_FRAME_LOCAL_NED``, velocity and yaw rate only (type mask ``0x05C7``), with
roll -> right, pitch -> forward, throttle -> up (``max_speed_*`` at full stick) and yaw
-> clockwise yaw rate, turned from the body to the world by the reported heading.
ArduPilot flies them in GUIDED (and stops after 3 s without one); PX4 in OFFBOARD,
which it enters only while set-points stream, so for PX4 (best effort, untested here)
the take-off is a climb in OFFBOARD rather than ``MAV_CMD_NAV_TAKEOFF``.

Axes: MAVLink's world is NED and its body FRD; ``Observation`` wants world ENU and body
FLU, so position is ``(y, x, -z)``, attitude ``(roll, -pitch, pi/2 - yaw)``, and the
IMU's specific force becomes body FLU acceleration less gravity, as the Tello's does.
With ``camera="render"`` each observation carries the QuadRoom camera rendered from the
reported pose (home at ``room_origin`` in the room, the room's x east), so SITL flights make image datasets.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mghdata.errors import BadArgumentError, LinkLostError, VehicleError
from mghdata.log.mavlink_events import MavlinkEvents, enum_name, is_arming_reason
from mghdata.quadroom.quad import GRAVITY
from mghdata.quadroom.room import rotation_from_rpy
from mghdata.vehicles.base import MAVLINK_EVENTS_KEY, Observation, RealVehicle
from mghdata.vehicles.stream_camera import BackgroundCamera, RenderedCamera, StreamCamera

log = logging.getLogger(__name__)

VELOCITY_YAW_RATE_MASK = 0x05C7
"""Ignore position, acceleration and yaw: velocity and yaw rate only (SITL's velocity-only 0x0DC7 less bit 11)."""
GCS_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER
ARDUPILOT_MODES = {"GUIDED": 4, "LAND": 9}
PX4_OFFBOARD = 6 << 16
"""PX4's custom mode of OFFBOARD: main mode 6 in bits 16-23."""
CONFIRM_TIMEOUT_S = 2.5
"""How long an accepted mode change may take to show in the HEARTBEAT (1 Hz on ArduPilot and PX4)."""
TELEMETRY = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "SCALED_IMU", "BATTERY_STATUS",
             "EXTENDED_SYS_STATE", "SYS_STATUS")
"""What we ask for; ATTITUDE and LOCAL_POSITION_NED must be granted, the rest where the autopilot has them."""
_REQUIRED = ("ATTITUDE", "LOCAL_POSITION_NED")
_STATE_MESSAGES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "HIGHRES_IMU", "SCALED_IMU"})
"""What observations are made of: a well-formed frame of these with NaN or infinity in it counts as bad data."""


def _finite(msg: mavlink.MAVLink_message) -> bool:
    return all(math.isfinite(value) for value in msg.to_dict().values() if isinstance(value, float))


@dataclass(frozen=True)
class MavlinkConfig:
    """Where the autopilot is, how patiently to wait for it, and how sticks map to set-points."""

    url: str = "tcp:127.0.0.1:5760"
    """A pymavlink connection string: tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, or a serial device."""
    baud: int = 57600
    """Serial links only."""
    camera: str = "none"
    """``render``: the QuadRoom camera from the reported pose (:class:`RenderedCamera`, at ``camera_fps``); ``none``:
    no frames; anything else is a video stream's URL or path (``rtsp://...``, ``udp://@:5600``, a file) read by
    :class:`StreamCamera`."""
    camera_size: tuple[int, int] = (320, 240)
    camera_fps: float = 15.0
    """``render`` only: frames per second (a stream has its own rate)."""
    room_origin: tuple[float, float, float] = (0.5, 0.0, 0.1)
    """The QuadRoom position (ENU) of the autopilot's local origin, its home: reported positions are the local
    ENU position plus this, so the rendered camera and the safety guard's geofence see the room."""
    connect_timeout_s: float = 5.0
    """Seconds to reach the autopilot and hear its first HEARTBEAT."""
    command_timeout_s: float = 1.0
    """Seconds to wait for one COMMAND_ACK."""
    retries: int = 3
    """Tries of a command whose ACK does not come."""
    arm_timeout_s: float = 60.0
    """Seconds to wait for the autopilot's pre-arm checks to pass (SYS_STATUS says when they do; SITL: about
    40 s after boot), and then to keep trying GUIDED and arming while it refuses."""
    arm_retry_s: float = 1.0
    takeoff_altitude_m: float = 1.0
    """Take-off height above home (the QuadRoom is 2.5 m high)."""
    takeoff_timeout_s: float = 20.0
    land_timeout_s: float = 30.0
    episode_start: tuple[float, float, float] | None = (1.0, 0.0, 1.1)
    """The QuadRoom position (ENU) each episode starts from, facing the target (+x): after the take-off and
    between episodes the vehicle flies there by velocity set-points, as a pilot repositions between runs. The
    default is 0.5 m in front of home at the take-off height, inside the geofence. ``None``: start where it is."""
    start_tolerance_m: float = 0.15
    """How near ``episode_start`` (and within 10 degrees of its heading) counts as there."""
    start_timeout_s: float = 20.0
    """Seconds to reach ``episode_start``; the episode starts where the vehicle is after that, with a warning."""
    telemetry_rate_hz: float = 10.0
    link_timeout_s: float = 1.0
    """Seconds without a message from the vehicle after which the link counts as lost."""
    max_speed_horizontal: float = 1.5
    """m/s at full roll or pitch stick."""
    max_speed_vertical: float = 1.0
    """m/s at full throttle stick."""
    max_yaw_rate: float = np.radians(90.0)
    """rad/s at full yaw stick."""
    control_rate_hz: float = 5.0

    def __post_init__(self) -> None:
        if not self.camera:
            raise BadArgumentError("MAVLink camera must be render, none or a video stream's URL, got ''")

    @property
    def camera_stream(self) -> str | None:
        """The video stream's URL, when the camera is one."""
        return None if self.camera in ("render", "none") else self.camera


def enu_from_ned(v: np.ndarray) -> np.ndarray:
    """A world vector NED -> ENU (the same swap both ways)."""
    return np.array([v[1], v[0], -v[2]], dtype=float)


def attitude_from_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """FRD body in NED (MAVLink's ATTITUDE) -> roll, pitch, yaw of the FLU body in ENU, yaw in (-pi, pi]."""
    return np.array([roll, -pitch, np.angle(np.exp(1j * (np.pi / 2 - yaw)))])


def stick_setpoint(action: np.ndarray, yaw_enu: float, config: MavlinkConfig) -> tuple[np.ndarray, float]:
    """Normalised ``[roll, pitch, throttle, yaw]`` -> NED velocity (m/s) and yaw rate (rad/s, clockwise)."""
    roll, pitch, throttle, yaw = action
    body = np.array([pitch * config.max_speed_horizontal, -roll * config.max_speed_horizontal,
                     throttle * config.max_speed_vertical])
    c, s = np.cos(yaw_enu), np.sin(yaw_enu)
    world = np.array([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])
    return enu_from_ned(world), float(yaw * config.max_yaw_rate)


class MavlinkVehicle(RealVehicle):
    """An autopilot flown by velocity set-points; connecting and the handshake happen on construction.

    Episodes are flown back to back in the air: ``start_episode`` takes off only when
    on the ground, then flies to ``episode_start``; ``end_episode`` hovers; ``land()`` or
    ``close()`` bring it down.
    ``bad_data`` counts what the parser skipped (garbage, truncated frames, bad CRCs).
    """

    name = "mavlink"

    def __init__(self, config: MavlinkConfig = MavlinkConfig()) -> None:
        self.config = config
        self.control_rate_hz = config.control_rate_hz
        self.flying = False
        self.bad_data = 0
        self.status_texts: deque[str] = deque(maxlen=50)
        """The autopilot's latest STATUSTEXT messages (arming refusals give their reasons there)."""
        self._complaints: deque[str] = deque(maxlen=10)  # texts of severity warning or worse: refusals' reasons
        self._complaints_heard = 0
        self._event_maker = MavlinkEvents()
        self._events: deque[dict] = deque(maxlen=1000)  # for the next observation's extras (bounded: unrecorded)
        self.granted: dict[str, bool] = {}
        self.target: tuple[int, int] | None = None
        self.autopilot: int | None = None
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._data = threading.Condition()  # the reader's messages, acks and heartbeat times
        self._latest: dict[str, object] = {}
        self._acks: dict[int, object] = {}
        self._heard_at = -np.inf  # monotonic time of the newest message from the vehicle
        self._eof = False
        self._next_tick = time.monotonic()
        self._camera: BackgroundCamera | None = None
        self._conn = self._connect()
        self._reader = threading.Thread(target=self._read, name="mavlink-reader", daemon=True)
        try:
            self._reader.start()
            self._discover()
            self._request_telemetry()
            if config.camera == "render":
                self._camera = RenderedCamera(self._pose, config.camera_size, config.camera_fps)
            elif config.camera_stream is not None:
                self._camera = StreamCamera(config.camera_stream, size=config.camera_size)
        except BaseException:
            self.close()
            raise

    # -- the Vehicle seam ------------------------------------------------------------------------------

    def start_episode(self, seed: int | None = None) -> Observation:
        if not self.flying:
            self.flying = True  # before the take-off: one half done must still be landed
            if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
                self._take_off_px4()
            else:
                self._take_off_ardupilot()
        if self.config.episode_start is not None:
            self._fly_to_start()
        self._next_tick = time.monotonic()
        obs = self._observation()
        obs.frames = obs.frames[-1:]  # a stream's backlog from the take-off: the newest frame only
        return obs

    def command(self, action: np.ndarray) -> None:
        """Send the sticks as a velocity and yaw-rate set-point (see the module docstring)."""
        action = np.clip(np.asarray(action, dtype=float), -1, 1)
        if action.shape == (3,):
            action = np.append(action, 0.0)
        attitude = self._get("ATTITUDE")
        yaw_enu = 0.0 if attitude is None else attitude_from_ned(attitude.roll, attitude.pitch, attitude.yaw)[2]
        velocity, yaw_rate = stick_setpoint(action, yaw_enu, self.config)
        self._send_velocity(velocity, yaw_rate)

    def observe(self) -> Observation:
        period = 1 / self.control_rate_hz
        self._next_tick += period
        delay = self._next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -period:  # a tick was missed: count from now rather than rush
            self._next_tick = time.monotonic()
        return self._observation()

    def end_episode(self) -> None:
        """Hover: the next episode starts in the air."""
        self.command(np.zeros(4))

    def land(self) -> None:
        """Stop, land (``MAV_CMD_NAV_LAND``) and wait until disarmed (on a lost link, only one try)."""
        self.command(np.zeros(4))
        lost = self._link_age() > self.config.link_timeout_s
        self._command(mavlink.MAV_CMD_NAV_LAND, retries=1 if lost else None)
        self.flying = False
        if not lost:
            self._wait_for(lambda: not self._armed(), self.config.land_timeout_s, "to land and disarm")

    def _release(self) -> None:
        self._stop.set()
        if self._reader.is_alive():
            self._reader.join()
        self._conn.close()
        if self._camera is not None:
            self._camera.close()

    def describe(self) -> dict:
        return {**super().describe(), "mavlink": asdict(self.config), "target": self.target,
                "autopilot": self.autopilot, "granted": self.granted}

    # -- the link --------------------------------------------------------------------------------------

    def _connect(self) -> mavutil.mavfile:
        c = self.config
        # MAVLink 2 from the first byte, as SITL speaks: pymavlink picks the dialect by this variable (and sets it
        # itself, process-wide, at the first MAVLink 2 byte it meets).
        os.environ["MAVLINK20"] = "1"
        try:
            return mavutil.mavlink_connection(c.url, baud=c.baud, source_system=255, source_component=GCS_COMPONENT,
                                              dialect="ardupilotmega", retries=max(1, round(c.connect_timeout_s / 0.5)),
                                              reconnect_delay=0.5)
        except (OSError, ValueError) as exc:
            raise VehicleError(f"cannot open the MAVLink link {c.url}: {exc}") from None

    def _read(self) -> None:
        """Receive (skipping and counting bad data) and send our 1 Hz GCS heartbeat, until stopped."""
        next_heartbeat = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_heartbeat:
                next_heartbeat = time.monotonic() + 1.0
                self._send(lambda mav: mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                          mavlink.MAV_STATE_ACTIVE))
            if self._eof or not self._conn.select(0.05):
                self._stop.wait(0.05 if self._eof else 0)
                continue
            before = self._conn.mav.total_bytes_received
            try:
                while (msg := self._conn.recv_msg()) is not None:
                    self._keep(msg)
            except OSError:
                self._eof = True
            if self._conn.mav.total_bytes_received == before and self.config.url.startswith("tcp:"):
                self._eof = True  # readable yet nothing came: the autopilot closed the connection

    def _keep(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or (kind in _STATE_MESSAGES and not _finite(msg)):
            self.bad_data += 1  # a NaN position would never trip the guard's geofence
            return
        with self._data:
            if kind == "HEARTBEAT" and self._conn.probably_vehicle_heartbeat(msg):
                if self.target is None:
                    self.target, self.autopilot = (msg.get_srcSystem(), msg.get_srcComponent()), msg.autopilot
                if (msg.get_srcSystem(), msg.get_srcComponent()) == self.target:
                    self._latest[kind] = msg
                    self._events.extend({**e, "time_ns": time.time_ns()} for e in self._event_maker.of(msg))
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg
            elif kind == "STATUSTEXT":
                self.status_texts.append(msg.text)
                if msg.severity <= mavlink.MAV_SEVERITY_WARNING:
                    self._complaints.append(msg.text)
                    self._complaints_heard += 1
                self._events.extend({**e, "time_ns": time.time_ns()} for e in self._event_maker.of(msg))
                log.info("%s says: %s", self.config.url, msg.text)
            elif self.target is not None and msg.get_srcSystem() == self.target[0]:
                self._latest[kind] = msg
            if self.target is not None and msg.get_srcSystem() == self.target[0]:
                self._heard_at = time.monotonic()
            self._data.notify_all()

    def _send(self, write: object) -> None:
        """One message out; the reader's heartbeats and our commands share the link."""
        with self._send_lock:
            try:
                write(self._conn.mav)
            except OSError:
                self._eof = True

    def _get(self, kind: str) -> object | None:
        with self._data:
            return self._latest.get(kind)

    def _link_age(self) -> float:
        with self._data:
            return time.monotonic() - self._heard_at

    def _where(self) -> str:
        return f"the MAVLink vehicle at {self.config.url}"

    def _wait_for(self, ready: object, timeout: float, what: str) -> None:
        with self._data:
            if not self._data.wait_for(lambda: ready() or self._eof, timeout):
                raise VehicleError(f"{self._where()} took more than {timeout:g} s {what}")
        if self._eof:
            raise VehicleError(f"{self._where()} closed the connection while waiting {what}")

    def _discover(self) -> None:
        """Wait for the first vehicle HEARTBEAT: its system and component are our target."""
        try:
            self._wait_for(lambda: self.target is not None, self.config.connect_timeout_s, "to send a HEARTBEAT")
        except VehicleError:
            raise VehicleError(f"no HEARTBEAT from {self._where()} in {self.config.connect_timeout_s:g} s: is the "
                               f"autopilot (or `mghdata emulate mavlink`) running there?") from None
        log.info("%s: system %d component %d, autopilot %d", self.config.url, *self.target, self.autopilot)

    def _command(self, command: int, *params: float, retries: int | None = None) -> int:
        """Send a COMMAND_LONG until its COMMAND_ACK comes; the ACK's result (``MAV_RESULT``)."""
        retries = self.config.retries if retries is None else retries
        params = (list(params) + [0.0] * 7)[:7]
        for confirmation in range(retries):
            with self._data:
                self._acks.pop(command, None)
            self._send(lambda mav, c=confirmation: mav.command_long_send(*self.target, command, c, *params))
            with self._data:
                if self._data.wait_for(lambda: command in self._acks or self._eof, self.config.command_timeout_s):
                    if command in self._acks:
                        return self._acks[command].result
            if self._eof:
                break
        raise VehicleError(f"{self._where()} did not acknowledge command {command} "
                           f"({retries} tries, {self.config.command_timeout_s:g} s each)")

    def _request_telemetry(self) -> None:
        interval_us = 1e6 / self.config.telemetry_rate_hz
        for kind in TELEMETRY:
            result = self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink, f"MAVLINK_MSG_ID_{kind}"),
                                   interval_us)
            self.granted[kind] = result == mavlink.MAV_RESULT_ACCEPTED
            if not self.granted[kind] and kind in _REQUIRED:
                raise VehicleError(f"{self._where()} refused to send {kind} (MAV_RESULT {result})")

    def _send_velocity(self, velocity_ned: np.ndarray, yaw_rate: float) -> None:
        boot_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self._send(lambda mav: mav.set_position_target_local_ned_send(
            boot_ms, *self.target, mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_YAW_RATE_MASK, 0, 0, 0,
            *velocity_ned, 0, 0, 0, 0, yaw_rate))

    # -- flying -----------------------------------------------------------------------------------------

    def _armed(self) -> bool:
        heartbeat = self._get("HEARTBEAT")
        return heartbeat is not None and bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def _altitude(self) -> float:
        """Height above home, metres (GLOBAL_POSITION_INT, else the local position)."""
        glob, local = self._get("GLOBAL_POSITION_INT"), self._get("LOCAL_POSITION_NED")
        if glob is not None:
            return glob.relative_alt / 1000
        return -local.z if local is not None else -np.inf

    @property
    def arming_reasons(self) -> list[str]:
        """The autopilot's latest distinct "PreArm: ..." / "Arm: ..." lines: why it does not arm."""
        with self._data:
            newest_first = dict.fromkeys(t for t in reversed(self.status_texts) if is_arming_reason(t))
        return list(newest_first)[:3]

    def _prearm_checks_fail(self) -> bool:
        """SYS_STATUS's pre-arm check bit says not yet (False where the autopilot does not report it)."""
        status, bit = self._get("SYS_STATUS"), mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return status is not None and bool(status.onboard_control_sensors_enabled & bit) \
            and not status.onboard_control_sensors_health & bit

    def _wait_for_prearm_checks(self) -> None:
        """Wait while the autopilot reports failing pre-arm checks, saying why every 10 s (asked for with
        ``MAV_CMD_RUN_PREARM_CHECKS``, which ArduPilot answers with its "PreArm: ..." lines)."""
        start = time.monotonic()
        deadline, note = start + self.config.arm_timeout_s, start
        if self.granted.get("SYS_STATUS"):
            with self._data:  # the first SYS_STATUS, asked for at connection, may not have come yet
                self._data.wait_for(lambda: "SYS_STATUS" in self._latest or self._eof, 2.0)
        while self._prearm_checks_fail():
            now = time.monotonic()
            if now > deadline:
                raise VehicleError(f"{self._where()}'s pre-arm checks failed for {self.config.arm_timeout_s:g} s: "
                                   f"{'; '.join(self.arming_reasons) or 'no reason given'}")
            if now >= note:
                heard = self._complaints_heard
                try:
                    self._command(mavlink.MAV_CMD_RUN_PREARM_CHECKS, retries=1)
                except VehicleError:
                    pass  # an autopilot without the command: its own periodic PreArm lines still come
                reasons = self._complaints_since(heard) or self.arming_reasons or ["no reason given yet"]
                log.warning("waiting for %s's pre-arm checks (%.0f s, at most %g): %s", self._where(), now - start,
                            self.config.arm_timeout_s, "; ".join(reasons))
                note += 10.0
            self._wait(0.5)

    def _complaints_since(self, heard_before: int) -> list[str]:
        """The warnings the autopilot gave after the first ``heard_before``; it says why it refused a command just
        after its COMMAND_ACK, so wait briefly for that."""
        with self._data:
            self._data.wait_for(lambda: self._complaints_heard > heard_before or self._eof, 0.5)
            fresh = min(self._complaints_heard - heard_before, len(self._complaints))
            return list(self._complaints)[len(self._complaints) - fresh:]

    def _until_accepted(self, what: str, send: Callable[[], int], shows: Callable[[], bool] | None = None) -> None:
        """Retry a command the autopilot refuses while it boots, logging its STATUSTEXT reasons. With ``shows``, an
        accepted command counts once the telemetry shows it: ArduPilot SITL acknowledges a mode change in its first
        moments and then finishes booting into its start mode all the same."""
        deadline = time.monotonic() + self.config.arm_timeout_s
        while True:
            heard = self._complaints_heard
            result = send()
            if result == mavlink.MAV_RESULT_ACCEPTED:
                if shows is None or self._within(shows, CONFIRM_TIMEOUT_S):
                    return
                reasons = [f"acknowledged, but its HEARTBEAT still says {self._mode_name()}"]
            else:
                unexplained = f"{enum_name('MAV_RESULT', result)} in {self._mode_name()}, no reason given"
                reasons = self._complaints_since(heard) or [unexplained]
            log.warning("%s refused %s: %s", self._where(), what, "; ".join(reasons))
            if time.monotonic() + self.config.arm_retry_s > deadline:
                raise VehicleError(f"{self._where()} refused {what} for {self.config.arm_timeout_s:g} s: "
                                   f"{'; '.join(dict.fromkeys(reasons))}")
            self._wait(self.config.arm_retry_s)

    def _within(self, ready: Callable[[], bool], timeout: float) -> bool:
        with self._data:
            return self._data.wait_for(lambda: ready() or self._eof, timeout) and not self._eof

    def _mode_name(self) -> str:
        heartbeat = self._get("HEARTBEAT")
        return mavutil.mode_string_v10(heartbeat) if heartbeat is not None else "nothing"

    def _in_mode(self, custom_mode: int) -> bool:
        heartbeat = self._get("HEARTBEAT")
        return heartbeat is not None and heartbeat.custom_mode == custom_mode

    def _enter_mode(self, name: str, custom_mode: int) -> None:
        self._until_accepted(name, lambda: self._set_mode(custom_mode), lambda: self._in_mode(custom_mode))

    def _set_mode(self, custom_mode: int) -> int:
        main, sub = (custom_mode >> 16 & 0xFF, custom_mode >> 24) if self.autopilot == mavlink.MAV_AUTOPILOT_PX4 \
            else (custom_mode, 0)
        return self._command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def _arm(self) -> int:
        return self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def _take_off_ardupilot(self) -> None:
        """GUIDED, its pre-arm checks (ArduPilot checks for the mode it is in: GUIDED needs a position estimate),
        arm and MAV_CMD_NAV_TAKEOFF (retried while refused), wait for 95 % of the height."""
        self._enter_mode("GUIDED", ARDUPILOT_MODES["GUIDED"])
        self._wait_for_prearm_checks()
        altitude = self.config.takeoff_altitude_m
        self._until_accepted("arming and take-off", lambda: self._arm_and_take_off(altitude))
        self._wait_for(lambda: self._altitude() >= 0.95 * altitude, self.config.takeoff_timeout_s,
                       f"to climb to {altitude:g} m")

    def _arm_and_take_off(self, altitude: float) -> int:
        """Arm, then take off: both as one try, since SITL can pass its pre-arm checks and arm a few seconds
        before its EKF lets it take off, and it disarms again 10 s after an arming without a take-off. GUIDED
        first if the autopilot has left it: SITL finishing its boot can drop a mode it showed a moment before."""
        if not self._in_mode(ARDUPILOT_MODES["GUIDED"]):
            log.warning("%s left GUIDED (now %s): asking again", self._where(), self._mode_name())
            self._enter_mode("GUIDED", ARDUPILOT_MODES["GUIDED"])
        result = self._arm()
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return result
        return self._command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)

    def _wait(self, seconds: float) -> None:
        """Wait; on PX4 with hover set-points streaming at 10 Hz, which OFFBOARD needs to be entered and kept."""
        if self.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            time.sleep(seconds)
            return
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._send_velocity(np.zeros(3), 0.0)
            time.sleep(min(0.1, max(0.0, end - time.monotonic())))

    def _take_off_px4(self) -> None:
        """Stream hover set-points, OFFBOARD, arm (streaming on while either is refused), then climb."""
        self._wait(1.0)  # PX4 enters OFFBOARD only with set-points arriving (> 2 Hz)
        self._wait_for_prearm_checks()
        self._enter_mode("OFFBOARD", PX4_OFFBOARD)
        self._until_accepted("arming", self._arm)
        altitude, deadline = self.config.takeoff_altitude_m, time.monotonic() + self.config.takeoff_timeout_s
        while self._altitude() < 0.95 * altitude:
            if time.monotonic() > deadline:
                raise VehicleError(f"{self._where()} took more than {self.config.takeoff_timeout_s:g} s to climb "
                                   f"to {altitude:g} m")
            climb = min(self.config.max_speed_vertical, altitude - self._altitude())
            self._send_velocity(np.array([0.0, 0.0, -climb]), 0.0)
            time.sleep(0.1)
        self._send_velocity(np.zeros(3), 0.0)

    def _fly_to_start(self) -> None:
        """Fly to ``episode_start`` facing +x: proportional velocity and yaw-rate set-points at 10 Hz."""
        c = self.config
        goal, deadline = np.asarray(c.episode_start, dtype=float), time.monotonic() + c.start_timeout_s
        while time.monotonic() < deadline:
            obs = self._observation(peek=True)
            if obs.position is None or obs.attitude is None:
                time.sleep(0.1)
                continue
            error, yaw = goal - obs.position, float(obs.attitude[2])  # ENU yaw; the goal's is 0
            if np.linalg.norm(error) < c.start_tolerance_m and abs(yaw) < np.radians(10):
                break
            velocity = np.clip(1.2 * error, -0.6 * c.max_speed_horizontal, 0.6 * c.max_speed_horizontal)
            velocity[2] = np.clip(velocity[2], -0.6 * c.max_speed_vertical, 0.6 * c.max_speed_vertical)
            yaw_rate_cw = float(np.clip(1.5 * yaw, -c.max_yaw_rate / 2, c.max_yaw_rate / 2))  # ENU ccw -> cw
            self._send_velocity(enu_from_ned(velocity), yaw_rate_cw)
            time.sleep(0.1)
        else:
            log.warning("%s did not reach the episode start %s in %g s; starting where it is", self._where(),
                        c.episode_start, c.start_timeout_s)
        self._send_velocity(np.zeros(3), 0.0)

    # -- observations ------------------------------------------------------------------------------------

    def _pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The reported QuadRoom position and body-to-world rotation, for the rendered camera."""
        att, local = self._get("ATTITUDE"), self._get("LOCAL_POSITION_NED")
        if local is None:
            return None
        rotation = np.eye(3) if att is None else rotation_from_rpy(*attitude_from_ned(att.roll, att.pitch, att.yaw))
        return enu_from_ned([local.x, local.y, local.z]) + self.config.room_origin, rotation

    def _observation(self, peek: bool = False) -> Observation:
        """The latest telemetry as an observation; a ``peek`` (our own, while flying to the start) leaves the
        camera's frames and the autopilot's events for the next observation the recorder gets."""
        age = self._link_age()
        if self._eof or age > self.config.link_timeout_s:
            why = "it closed the connection" if self._eof else f"nothing heard for {min(age, 1e9):.1f} s"
            raise LinkLostError(f"lost the link to {self._where()}: {why}")
        with self._data:
            latest = dict(self._latest)
        att, local = latest.get("ATTITUDE"), latest.get("LOCAL_POSITION_NED")
        attitude = None if att is None else attitude_from_ned(att.roll, att.pitch, att.yaw)
        position = None if local is None else enu_from_ned([local.x, local.y, local.z]) + self.config.room_origin
        rotation = rotation_from_rpy(*attitude) if attitude is not None else np.eye(3)
        velocity = np.zeros(3) if local is None else rotation.T @ enu_from_ned([local.vx, local.vy, local.vz])
        acceleration = self._acceleration(latest, attitude)
        frames = [] if self._camera is None or peek else self._camera.take()
        extras = {"bad_data": self.bad_data, "armed": self._armed()}
        if not peek:
            with self._data:
                extras[MAVLINK_EVENTS_KEY], self._events = list(self._events), deque(maxlen=self._events.maxlen)
        battery = latest.get("BATTERY_STATUS")
        if battery is not None and battery.battery_remaining >= 0:
            extras["battery_pct"] = float(battery.battery_remaining)
        ext = latest.get("EXTENDED_SYS_STATE")
        if ext is not None:
            extras["landed_state"] = int(ext.landed_state)
        state = np.concatenate([velocity, acceleration]).astype(np.float32)
        return Observation(time.time_ns(), frames, state, position=position, attitude=attitude, extras=extras)

    @staticmethod
    def _acceleration(latest: dict, attitude: np.ndarray | None) -> np.ndarray:
        """Body FLU acceleration: the IMU's FRD specific force turned to FLU, less gravity (zero at a hover)."""
        imu, scaled = latest.get("HIGHRES_IMU"), latest.get("SCALED_IMU")
        if imu is not None:
            force = np.array([imu.xacc, -imu.yacc, -imu.zacc])
        elif scaled is not None:
            force = np.array([scaled.xacc, -scaled.yacc, -scaled.zacc]) * GRAVITY / 1000  # milli-g
        else:
            return np.zeros(3)
        roll, pitch = (0.0, 0.0) if attitude is None else attitude[:2]
        return force - rotation_from_rpy(roll, pitch, 0.0).T @ np.array([0.0, 0.0, GRAVITY])
