"""An ArduCopter (MAVLink 2 over TCP, as its SITL serves port 5760) or a PX4 (over UDP, as its SITL's offboard link
talks to port 14540) on loopback, flown by the QuadRoom physics.

It behaves as a real ArduCopter SITL was seen to: a HEARTBEAT at 1 Hz and nothing else
until a ground station asks (``MAV_CMD_SET_MESSAGE_INTERVAL``, or the older
``REQUEST_DATA_STREAM`` that MAVProxy sends); ``LOCAL_POSITION_NED`` only once the
"EKF" has an origin (``origin_s`` after ``start()``); GUIDED accepted while disarmed (ArduPilot checks
a mode's needs only when armed) and refused armed before the origin; the pre-arm checks failing until
``arm_ready_s``: SYS_STATUS's pre-arm bit unhealthy, ``MAV_CMD_RUN_PREARM_CHECKS`` answered with a
"PreArm: ..." STATUSTEXT and an arming command refused with an "Arm: ..." one. GUIDED +
``MAV_CMD_NAV_TAKEOFF`` climbs to the height above home; ``MAV_CMD_NAV_LAND`` (or LAND
mode) descends and disarms on the floor. ``SET_POSITION_TARGET_LOCAL_NED`` velocity
set-points (LOCAL_NED or the body frames; position targets are ignored) fly it in GUIDED
and lapse after 3 s as ArduCopter's do. The SimQuad's sticks are themselves body
velocity set-points, so a set-point maps exactly to sticks (velocity / the stick's top
speed); the take-off and landing climb by a P-controller on height.

``autopilot="px4"`` is a PX4 instead, as far as a ground station sees: its HEARTBEAT says
PX4 with PX4's custom modes (main mode in bits 16-23, sub mode in 24-31), OFFBOARD is
accepted (and arming in it) only while set-points stream (one within ``offboard_loss_s``,
0.5 s), flies them, an armed OFFBOARD vehicle on the floor climbs when a set-point asks it
up (PX4 has no take-off in OFFBOARD), set-points that stop for that long in the air fall
back to AUTO.LOITER (PX4's offboard-loss failsafe), and ``MAV_CMD_NAV_LAND`` is AUTO.LAND.

The PX4 talks UDP as PX4 SITL's offboard link does (``mavlink start -u 14580 -o 14540``):
it binds ``host:port`` (127.0.0.1:14580) and sends its HEARTBEATs from boot to
``client_host:client_port`` (127.0.0.1:14540, where a client's ``udpin:`` listens); once
a datagram comes from the client's host it answers that datagram's source address.
Datagrams from any other host are dropped unread (``foreign_packets`` counts them),
for safety; PX4 itself locks onto its first sender, from any host, until it reboots.

Home, the local frame's origin, is where it starts: on the floor at (0.5, 0) of the
room, facing the target wall, and the room's x is east (heading 90°); so the local NED
position is ``(y, x, -z)`` of the room position less home's. One client at a time; over
TCP a new one after a disconnect starts with no telemetry requested. Faults for tests:
``drop_after_s`` goes silent (sends nothing, ignores everything), ``inject()`` puts
raw bytes (garbage, broken frames) on the wire.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.quadroom.quad import GRAVITY, QuadDynamics
from mghdata.quadroom.room import rotation_from_rpy
from mghdata.vehicles.mavlink import ARDUPILOT_MODES, PX4_OFFBOARD, enu_from_ned, mavlink
from mghdata.vehicles.sim import SimConfig

_TICK_S = 0.01
_DATAGRAMS_PER_TICK = 256  # a flood of datagrams still leaves the physics its ticks


def _px4(main: int, sub: int = 0) -> int:
    return main << 16 | sub << 24


@dataclass(frozen=True)
class _Flavour:
    """What differs between the autopilots, as a ground station sees it: names of custom modes and roles."""

    autopilot: int
    modes: dict[str, int]
    start: str
    """The mode at boot."""
    setpoints: str
    """The mode that flies set-points."""
    land: str
    needs_position: tuple[str, ...]
    failsafe: str | None = None
    """The mode set-points falling silent for ``offboard_loss_s`` in the air switch to (PX4's offboard loss)."""
    transport: str = "tcp"
    """``tcp``: listen for one client; ``udp``: send to the client's address from a bound port."""
    port: int = 5760
    """The port served from, as the autopilot's SITL does: TCP 5760, UDP 14580."""


_FLAVOURS = {
    "ardupilot": _Flavour(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                          {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                           "BRAKE": 17, **ARDUPILOT_MODES},
                          "STABILIZE", "GUIDED", "LAND", ("AUTO", "GUIDED", "LOITER", "RTL", "BRAKE")),
    "px4": _Flavour(mavlink.MAV_AUTOPILOT_PX4,
                    {"MANUAL": _px4(1), "ALTCTL": _px4(2), "POSCTL": _px4(3), "AUTO.LOITER": _px4(4, 3),
                     "AUTO.RTL": _px4(4, 5), "AUTO.LAND": _px4(4, 6), "OFFBOARD": PX4_OFFBOARD},
                    "MANUAL", "OFFBOARD", "AUTO.LAND", ("POSCTL", "AUTO.LOITER", "AUTO.RTL", "OFFBOARD"),
                    failsafe="AUTO.LOITER", transport="udp", port=14580),
}
_HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot SITL's default home (CMAC), degrees and metres AMSL
_EARTH_RADIUS_M = 6_378_137.0
_DEFAULT_RATE_HZ = 4.0   # an interval of 0 asks for "the default rate"
_SETPOINT_TIMEOUT_S = 3.0
_VELOCITY_IGNORED = 0b111000  # type-mask bits 3-5
_YAW_RATE_IGNORED = 1 << 11
_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
_STREAMS = {  # REQUEST_DATA_STREAM's groups, as ArduPilot fills them
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("HIGHRES_IMU", "SCALED_IMU"),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE"),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
}
TELEMETRY = tuple(name for names in _STREAMS.values() for name in names)
"""The messages the emulator can stream."""


@dataclass(frozen=True)
class MavlinkEmulatorConfig:
    """Where the emulator serves (and to whom, over UDP), how long it boots, and its faults."""

    host: str = "127.0.0.1"
    """The address bound: TCP's listener (ArduPilot) or UDP's own end (PX4); loopback unless told."""
    port: int | None = None
    """The TCP port listened on or the UDP port sent from; ``None``: the autopilot's own (5760 as ArduPilot SITL
    serves, 14580 as PX4 SITL's offboard link binds); 0: any free one (see ``MavlinkEmulator.port``)."""
    autopilot: str = "ardupilot"
    """``ardupilot`` (ArduCopter, over TCP) or ``px4`` (over UDP): the heartbeat, the custom modes and how
    set-points fly."""
    client_host: str = "127.0.0.1"
    """UDP only: the ground station's host. HEARTBEATs go there from boot; datagrams from other hosts are dropped."""
    client_port: int = 14540
    """UDP only: the port HEARTBEATs go to until the client is heard (PX4 SITL's ``-o 14540``, which MAVSDK and
    ``udpin:0.0.0.0:14540`` listen on); after that replies go to the port the client sends from."""
    offboard_loss_s: float = 0.5
    """PX4: seconds a set-point keeps OFFBOARD fed (PX4's ``COM_OF_LOSS_T``). With none newer OFFBOARD and arming
    in it are refused, and an OFFBOARD flight falls back to AUTO.LOITER. 0.5 s is the "> 2 Hz" PX4's docs ask
    for; PX4's own default is 1.0 s."""
    boot_s: float = 0.0
    """Seconds after start until boot ends by setting the start mode again: a mode change before then is
    acknowledged and shown, then lost (ArduPilot SITL: its first moments, before "ArduPilot Ready")."""
    origin_s: float = 0.0
    """Seconds after start before the EKF origin is set: LOCAL_POSITION_NED and GUIDED wait for it (SITL: ~18)."""
    arm_ready_s: float = 0.0
    """Seconds after start before arming is accepted (SITL: ~40)."""
    drop_after_s: float | None = None
    """Go silent this many seconds after ``start()`` (a lost link)."""
    max_rate_hz: float = 50.0
    """The fastest a message is streamed, whatever is asked."""
    climb_speed: float = 0.8
    """m/s of take-off and landing at most."""
    battery_drain_pct_per_min: float = 4.0
    system_id: int = 1
    component_id: int = 1
    sim: SimConfig = field(default_factory=SimConfig)
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.autopilot not in _FLAVOURS:
            raise BadArgumentError(f"autopilot must be one of {', '.join(_FLAVOURS)}, got {self.autopilot!r}")
        if not (self.port is None or 0 <= self.port < 65536) or not 0 < self.client_port < 65536:
            raise BadArgumentError(f"ports must be 1-65535 (0: any free one to serve from), got port {self.port} "
                                   f"and client port {self.client_port}")
        if self.client_host in ("", "0.0.0.0"):
            raise BadArgumentError("client_host must be the ground station's address (PX4 SITL's: 127.0.0.1), not "
                                   f"a wildcard, got {self.client_host!r}")
        if self.offboard_loss_s <= 0:
            raise BadArgumentError(f"offboard_loss_s must be above 0, got {self.offboard_loss_s}")


class MavlinkEmulator:
    """The emulated autopilot; ``start()``/``stop()`` or a ``with`` block run it in a background thread."""

    def __init__(self, config: MavlinkEmulatorConfig = MavlinkEmulatorConfig()) -> None:
        self.config = config
        self.flavour = _FLAVOURS[config.autopilot]
        spec = config.sim
        self.dynamics = QuadDynamics(spec.quad, np.random.default_rng(config.seed))
        self.home = np.array([0.5, 0.0, spec.quad.radius])
        """The room position (ENU) of the local origin."""
        self.dynamics.reset(self.home, 0.0)
        self.armed = False
        self.mode = self.flavour.modes[self.flavour.start]
        """The custom mode, in the autopilot's own numbers."""
        self._booted = self.config.boot_s <= 0
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.bad_data = 0
        self.messages_received = 0
        self.foreign_packets = 0
        """UDP: datagrams from a host other than ``client_host``, dropped unread."""
        self.peer = (config.client_host, config.client_port)
        """UDP: where it sends, the configured client until a datagram from the client's host names its source."""
        self.intervals: dict[str, float] = {}
        """Seconds between sends of each streamed message, as the client asked."""
        self._due: dict[str, float] = {}
        self._takeoff_z: float | None = None
        self._setpoint: tuple[float, np.ndarray] | None = None   # (monotonic time, sticks)
        self._setpoint_heard = -np.inf   # monotonic time of the newest set-point, flown or not
        self._battery = 100.0
        self._stop = threading.Event()
        self._wire = threading.Lock()   # the client socket (UDP: the peer): the loop's sends and inject()
        self._thread: threading.Thread | None = None
        self._listener: socket.socket | None = None   # TCP
        self._client: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._client_ip = config.client_host   # the numeric address datagrams are checked against
        self._mav = self._new_mav()
        self._started = time.monotonic()

    # -- lifecycle -----------------------------------------------------------------------------------

    def start(self) -> MavlinkEmulator:
        c = self.config
        port = self.flavour.port if c.port is None else c.port
        udp = self.flavour.transport == "udp"
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if udp else socket.SOCK_STREAM)
        try:
            if udp:
                self._client_ip = socket.gethostbyname(c.client_host)
            else:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((c.host, port))
        except OSError as exc:
            sock.close()
            raise BadArgumentError(f"cannot serve MAVLink on {'UDP' if udp else 'TCP'} {c.host}:{port} (client "
                                   f"{c.client_host}): {exc.strerror or exc}") from None
        if udp:
            sock.setblocking(False)
            self._udp = sock
        else:
            sock.listen(1)
            self._listener = sock
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name="mavlink-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the sockets; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._drop_client()
        for sock in (self._listener, self._udp):
            if sock is not None:
                sock.close()
        self._listener = self._udp = None

    @property
    def port(self) -> int:
        """The bound TCP or UDP port (the one chosen when configured as 0)."""
        return (self._listener or self._udp).getsockname()[1]

    @property
    def url(self) -> str:
        """The pymavlink connection string a client uses: ``tcp:HOST:PORT``, or over UDP ``udpin:`` the client's."""
        if self.flavour.transport == "udp":
            return f"udpin:{self.config.client_host}:{self.config.client_port}"
        return f"tcp:{self.config.host}:{self.port}"

    def __enter__(self) -> MavlinkEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def inject(self, raw: bytes) -> None:
        """Put raw bytes on the wire to the client (over UDP, one datagram), as a noisy link would."""
        with self._wire:
            if self._udp is not None:
                self._udp.sendto(raw, self.peer)
            elif self._client is not None:
                self._client.sendall(raw)

    # -- the link ------------------------------------------------------------------------------------

    def _new_mav(self) -> mavlink.MAVLink:
        mav = mavlink.MAVLink(self, srcSystem=self.config.system_id, srcComponent=self.config.component_id)
        mav.robust_parsing = True  # a broken frame becomes BAD_DATA, counted, never an exception
        return mav

    def write(self, buf: bytes) -> None:
        """pymavlink's output: to the client, unless silent."""
        with self._wire:
            if self._silent():
                return
            if self._udp is not None:
                try:
                    self._udp.sendto(buf, self.peer)
                except OSError:
                    pass  # nobody listening there yet (port unreachable): UDP loses it, as PX4's sends are lost
                return
            if self._client is None:
                return
            try:
                self._client.sendall(buf)
            except OSError:
                self._client.close()
                self._client = None

    def _drop_client(self) -> None:
        with self._wire:
            if self._client is not None:
                self._client.close()
                self._client = None
        self.intervals.clear()
        self._due.clear()

    def _silent(self) -> bool:
        after = self.config.drop_after_s
        return after is not None and time.monotonic() - self._started >= after

    def _elapsed(self) -> float:
        return time.monotonic() - self._started

    def _serve(self) -> None:
        """Accept a client (TCP), take its messages, fly, and send what is due; every ``_TICK_S``."""
        last = next_heartbeat = time.monotonic()
        while not self._stop.is_set():
            watched = [self._udp or self._client or self._listener]
            readable, _, _ = select.select(watched, [], [], _TICK_S)
            if readable and self._udp is not None:
                self._receive_datagrams()
            elif readable and self._client is None:
                client, _ = self._listener.accept()
                client.settimeout(1.0)  # a client that stops reading is dropped, not waited for
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                with self._wire:
                    self._client = client
                self._mav = self._new_mav()
            elif readable:
                self._receive()
            now = time.monotonic()
            self._fly(now - last)
            last = now
            if self._client is None and self._udp is None:  # over UDP it talks from boot, as PX4 does
                continue
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                self._heartbeat()
            for name, period in list(self.intervals.items()):
                if now >= self._due.get(name, 0.0):
                    self._due[name] = max(self._due.get(name, now) + period, now - period)
                    self._telemetry(name)

    def _receive(self) -> None:
        try:
            data = self._client.recv(4096)
        except OSError:
            data = b""
        if not data:
            self._drop_client()
            return
        self._parse(data)

    def _receive_datagrams(self) -> None:
        """The datagrams waiting (a tick's worth): the client host's are parsed, and their source becomes the peer."""
        for _ in range(_DATAGRAMS_PER_TICK):
            try:
                data, source = self._udp.recvfrom(65535)
            except ConnectionRefusedError:  # an earlier send's port-unreachable, reported here on some systems
                continue
            except OSError:  # nothing more waiting
                return
            if source[0] != self._client_ip:
                self.foreign_packets += 1
                continue
            if not self._silent():
                with self._wire:
                    self.peer = source
            self._parse(data)

    def _parse(self, data: bytes) -> None:
        if self._silent():
            return
        for msg in self._mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.bad_data += 1
                continue
            self.messages_received += 1
            self._handle(msg)

    # -- commands ------------------------------------------------------------------------------------

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if getattr(msg, "target_system", self.config.system_id) not in (0, self.config.system_id):
            return
        if kind == "COMMAND_LONG":
            result = self._command(msg)
            self._mav.command_ack_send(msg.command, result, target_system=msg.get_srcSystem(),
                                       target_component=msg.get_srcComponent())
        elif kind == "SET_MODE":
            self._mav.command_ack_send(mavlink.MAVLINK_MSG_ID_SET_MODE, self._set_mode(msg.custom_mode))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._velocity_setpoint(msg)
        elif kind == "REQUEST_DATA_STREAM":
            names = TELEMETRY if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL else \
                _STREAMS.get(msg.req_stream_id, ())
            for name in names:
                self._set_interval(name, 1e6 / msg.req_message_rate if msg.start_stop and msg.req_message_rate
                                   else -1)

    def _command(self, msg: mavlink.MAVLink_message) -> int:
        c, p = msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = mavlink.mavlink_map.get(int(p[0]))
            name = None if name is None else name.msgname
            return self._set_interval(name, p[1])
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = getattr(mavlink.mavlink_map.get(int(p[0])), "msgname", None)
            if name not in TELEMETRY:
                return mavlink.MAV_RESULT_FAILED
            self._telemetry(name)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] == 1, p[1] == 21196)
        if c == mavlink.MAV_CMD_RUN_PREARM_CHECKS:
            if self._prearm_failure() is not None:
                self._statustext(f"PreArm: {self._prearm_failure()}")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_UNSUPPORTED
            px4 = self.flavour.autopilot == mavlink.MAV_AUTOPILOT_PX4
            return self._set_mode(_px4(int(p[1]), int(p[2])) if px4 else int(p[1]))
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._take_off(p[6])
        if c == mavlink.MAV_CMD_NAV_LAND:
            return self._set_mode(self._mode_of("land"))
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _set_interval(self, name: str | None, interval_us: float) -> int:
        if name not in TELEMETRY:
            return mavlink.MAV_RESULT_FAILED
        if interval_us < 0:
            self.intervals.pop(name, None)
        else:
            rate = _DEFAULT_RATE_HZ if interval_us == 0 else 1e6 / interval_us
            self.intervals[name] = 1 / min(rate, self.config.max_rate_hz)
            self._due[name] = time.monotonic()
        return mavlink.MAV_RESULT_ACCEPTED

    def _statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL) -> None:
        self._mav.statustext_send(severity, text.encode()[:50])

    def _arm(self, arm: bool, force: bool) -> int:
        if not arm:
            if self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND and not force:
                self._statustext("Disarm: vehicle is flying")
                return mavlink.MAV_RESULT_FAILED
            self._disarm()
            return mavlink.MAV_RESULT_ACCEPTED
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if self._offboard_without_setpoints() and not force:
            self._statustext("Arming denied: no offboard signal")
            return mavlink.MAV_RESULT_FAILED
        if self._prearm_failure() is not None and not force:
            px4 = self.flavour.autopilot == mavlink.MAV_AUTOPILOT_PX4
            self._statustext(f"{'Preflight Fail' if px4 else 'Arm'}: {self._prearm_failure()}")
            return mavlink.MAV_RESULT_FAILED
        self.armed = True
        self._statustext("Arming motors", mavlink.MAV_SEVERITY_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def _prearm_failure(self) -> str | None:
        """Why the pre-arm checks fail now, as ArduPilot words it (None once they pass)."""
        if self._elapsed() >= self.config.arm_ready_s:
            return None
        return "AHRS: waiting for home" if self._elapsed() < self.config.origin_s else "Need Position Estimate"

    def _disarm(self) -> None:
        self.armed, self._takeoff_z, self._setpoint = False, None, None
        self._statustext("Disarming motors", mavlink.MAV_SEVERITY_INFO)

    def _mode_of(self, role: str) -> int:
        """The custom mode of a role of the flavour: ``setpoints``, ``land``, ``failsafe``."""
        return self.flavour.modes[getattr(self.flavour, role)]

    def _offboard_without_setpoints(self, mode: int | None = None) -> bool:
        """PX4: is ``mode`` (the current one by default) OFFBOARD with no set-point within ``offboard_loss_s``?"""
        mode = self.mode if mode is None else mode
        return self.flavour.autopilot == mavlink.MAV_AUTOPILOT_PX4 and mode == self._mode_of("setpoints") \
            and time.monotonic() - self._setpoint_heard >= self.config.offboard_loss_s

    def _set_mode(self, custom_mode: int) -> int:
        f = self.flavour
        if custom_mode not in f.modes.values():
            return mavlink.MAV_RESULT_UNSUPPORTED
        checked = self.armed or f.autopilot == mavlink.MAV_AUTOPILOT_PX4  # ArduPilot: only when armed
        if custom_mode in {f.modes[m] for m in f.needs_position} and self._elapsed() < self.config.origin_s \
                and checked:
            self._statustext("Mode change failed: requires position")
            return mavlink.MAV_RESULT_FAILED
        if self._offboard_without_setpoints(custom_mode):
            self._statustext("Switching to Offboard is currently not possible")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self.mode, self._setpoint = custom_mode, None
        if custom_mode == self._mode_of("land") and self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND:
            self._takeoff_z = None
            self.landed_state = mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_RESULT_ACCEPTED

    def _take_off(self, altitude: float) -> int:
        if self.flavour.autopilot == mavlink.MAV_AUTOPILOT_PX4:  # AUTO.TAKEOFF is not emulated: climb in OFFBOARD
            return mavlink.MAV_RESULT_UNSUPPORTED
        if not self.armed or self.mode != self._mode_of("setpoints"):
            self._statustext("Takeoff: " + ("not armed" if not self.armed else "not in GUIDED"))
            return mavlink.MAV_RESULT_FAILED
        if self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND:
            return mavlink.MAV_RESULT_FAILED
        room, r = self.config.sim.room, self.config.sim.quad.radius
        self._takeoff_z = min(r + max(altitude, 0.3), room.height - 2 * r)  # under the QuadRoom's ceiling
        self.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_RESULT_ACCEPTED

    def _velocity_setpoint(self, msg: mavlink.MAVLink_message) -> None:
        """A velocity (and yaw-rate) set-point in GUIDED or OFFBOARD -> the sticks that fly it (see above)."""
        self._setpoint_heard = time.monotonic()
        flying = (mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF)
        if self.flavour.autopilot == mavlink.MAV_AUTOPILOT_PX4 and self.armed and msg.vz < 0:
            flying += (mavlink.MAV_LANDED_STATE_ON_GROUND,)  # OFFBOARD takes off when asked up
        if self.mode != self._mode_of("setpoints") or self.landed_state not in flying \
                or msg.type_mask & _VELOCITY_IGNORED:
            return
        quad, d = self.config.sim.quad, self.dynamics
        world = enu_from_ned([msg.vx, msg.vy, msg.vz])
        if msg.coordinate_frame in _BODY_FRAMES:  # forward-right-down about the heading
            body = np.array([msg.vx, -msg.vy, -msg.vz])
        elif msg.coordinate_frame in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED):
            c, s = np.cos(d.yaw), np.sin(d.yaw)
            body = np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1], world[2]])
        else:
            return
        yaw = 0.0 if msg.type_mask & _YAW_RATE_IGNORED else msg.yaw_rate / quad.max_yaw_rate
        sticks = np.array([-body[1] / quad.max_horizontal_speed, body[0] / quad.max_horizontal_speed,
                           body[2] / quad.max_vertical_speed, yaw])
        self._setpoint = (time.monotonic(), np.clip(sticks, -1, 1))
        self._takeoff_z, self.landed_state = None, mavlink.MAV_LANDED_STATE_IN_AIR  # as GUIDED's, it ends a take-off

    # -- the flight ----------------------------------------------------------------------------------

    def _fly(self, dt: float) -> None:
        """Advance the physics while armed and off the floor: take-off, landing, set-points or a hover."""
        d, spec = self.dynamics, self.config.sim
        ground = spec.quad.radius
        if not self.armed or self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            return
        climb = self.config.climb_speed / spec.quad.max_vertical_speed
        command = np.zeros(4)
        if self.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF:
            command[2] = np.clip(2.0 * (self._takeoff_z - d.position[2]), -climb, climb)
            if d.position[2] >= self._takeoff_z - 0.03:
                self._takeoff_z, self.landed_state = None, mavlink.MAV_LANDED_STATE_IN_AIR
        elif self.landed_state == mavlink.MAV_LANDED_STATE_LANDING:
            command[2] = -np.clip(2.0 * (d.position[2] - ground) + 0.2, 0, climb)
        elif self._setpoint is not None and time.monotonic() - self._setpoint[0] < _SETPOINT_TIMEOUT_S:
            command = self._setpoint[1]
        lapsed = time.monotonic() - self._setpoint_heard > self.config.offboard_loss_s
        if self.flavour.failsafe and self.mode == self._mode_of("setpoints") and lapsed \
                and self.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            self._statustext("Failsafe enabled: no offboard")
            self.mode, self._setpoint, command = self._mode_of("failsafe"), None, np.zeros(4)
        d.command = command
        d.advance(dt)
        room, r = spec.room, spec.quad.radius  # the walls stop it
        d.position = np.clip(d.position, [r, -room.width / 2 + r, r],
                             [room.length - r, room.width / 2 - r, room.height - r])
        self._battery = max(0.0, self._battery - self.config.battery_drain_pct_per_min * dt / 60)
        if self.landed_state == mavlink.MAV_LANDED_STATE_LANDING and d.position[2] <= ground + 0.01:
            d.reset(np.array([d.position[0], d.position[1], ground]), d.yaw)
            self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
            self._disarm()

    # -- telemetry -----------------------------------------------------------------------------------

    def _heartbeat(self) -> None:
        if not self._booted and self._elapsed() >= self.config.boot_s:
            self.mode, self._booted = self.flavour.modes[self.flavour.start], True
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode in {self.flavour.modes[m] for m in self.flavour.needs_position}:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        self._mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.flavour.autopilot, base, self.mode,
                                 mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)

    def _telemetry(self, name: str) -> None:
        """Send one message of the current state, in MAVLink's axes (NED world, FRD body)."""
        d, mav = self.dynamics, self._mav
        boot_ms = int(self._elapsed() * 1000)
        roll, pitch, yaw = d.attitude()
        position, velocity = enu_from_ned(d.position - self.home), enu_from_ned(d.velocity)  # NED: its own inverse
        height = -position[2]
        yaw_rate = float(d.command[3] * self.config.sim.quad.max_yaw_rate) if self.armed else 0.0
        if name == "ATTITUDE":
            mav.attitude_send(boot_ms, roll, -pitch, math.remainder(math.pi / 2 - yaw, 2 * math.pi), 0.0, 0.0,
                              yaw_rate)
        elif name == "LOCAL_POSITION_NED":
            if self._elapsed() >= self.config.origin_s:
                mav.local_position_ned_send(boot_ms, *position, *velocity)
        elif name == "GLOBAL_POSITION_INT":
            lat, lon, alt = _HOME
            lat += math.degrees(position[0] / _EARTH_RADIUS_M)
            lon += math.degrees(position[1] / (_EARTH_RADIUS_M * math.cos(math.radians(lat))))
            heading = round(math.degrees(math.pi / 2 - yaw) % 360 * 100)
            mav.global_position_int_send(boot_ms, round(lat * 1e7), round(lon * 1e7), round((alt + height) * 1000),
                                         round(height * 1000), *(round(v * 100) for v in velocity), heading)
        elif name in ("HIGHRES_IMU", "SCALED_IMU"):
            rotation = rotation_from_rpy(roll, pitch, yaw)
            force = rotation.T @ (d.acceleration + [0.0, 0.0, GRAVITY])
            force = force + d.rng.normal(0, self.config.sim.quad.imu_acceleration_noise, 3)
            frd = np.array([force[0], -force[1], -force[2]])
            if name == "HIGHRES_IMU":
                mav.highres_imu_send(boot_ms * 1000, *frd, 0.0, 0.0, yaw_rate, 0.2, 0.0, 0.4, 945.0, 0.0, height,
                                     35.0, 0x1FFF)
            else:
                mav.scaled_imu_send(boot_ms, *(round(v * 1000 / GRAVITY) for v in frd), 0, 0,
                                    round(yaw_rate * 1000), 200, 0, 400)
        elif name == "BATTERY_STATUS":
            millivolts = round(12600 + 4200 * self._battery / 100)
            mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
                                    [millivolts] + [65535] * 9, 1500 if self.armed else 50, -1, -1,
                                    round(self._battery))
        elif name == "SYS_STATUS":
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            healthy = prearm if self._prearm_failure() is None else 0
            mav.sys_status_send(prearm, prearm, healthy, 100, round(12600 + 4200 * self._battery / 100),
                                1500 if self.armed else 50, round(self._battery), 0, 0, 0, 0, 0, 0)
        elif name == "EXTENDED_SYS_STATE":
            mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state)
