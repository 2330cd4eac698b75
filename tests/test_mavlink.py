"""The MAVLink vehicle against the MAVLink emulator on loopback: pymavlink on both sides, real TCP (ArduPilot) and
UDP (PX4), free ports."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np
import pytest

from dataset_tools.validate import validate
from mghdata.errors import LinkLostError, VehicleError
from mghdata.log.reader import FlightLogReader
from mghdata.quadroom.pilots import RandomPilot
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig
from mghdata.vehicles.guard import guarded
from mghdata.vehicles.mavlink import PX4_OFFBOARD, MavlinkConfig, MavlinkVehicle, mavlink, mavutil


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    leaked = [t.name for t in set(threading.enumerate()) - before if t.name.startswith("mavlink")]
    assert not leaked, f"threads left running: {leaked}"


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody holds now, for a client's ``udpin:`` (the emulator sends to it, so it must be known first)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def px4(**fields: object) -> MavlinkEmulatorConfig:
    """A PX4 emulator's config on free ports: it binds any free one and sends to a free one for the client."""
    return MavlinkEmulatorConfig(**{"autopilot": "px4", "port": 0, "client_port": free_udp_port(), **fields})


def wait_until(ready: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Poll until ``ready()``, at most ``timeout`` seconds (a bound a loaded machine meets, not a timing)."""
    deadline = time.monotonic() + timeout
    while not ready() and time.monotonic() < deadline:
        time.sleep(0.02)
    return ready()


@pytest.fixture
def fly() -> Iterator[Callable[..., tuple[MavlinkEmulator, MavlinkVehicle]]]:
    """``fly(vehicle={...}, **emulator_fields)``: a started emulator, a vehicle connected to it; both closed after."""
    opened: list = []

    def make(vehicle: dict | None = None, **emulator: object) -> tuple[MavlinkEmulator, MavlinkVehicle]:
        base = px4(seed=0) if emulator.get("autopilot") == "px4" else MavlinkEmulatorConfig(port=0, seed=0)
        emu = MavlinkEmulator(replace(base, **emulator)).start()
        opened.append(emu)
        config = MavlinkConfig(url=emu.url, connect_timeout_s=3, arm_retry_s=0.3, arm_timeout_s=10)
        craft = MavlinkVehicle(replace(config, **(vehicle or {})))
        opened.append(craft)
        return emu, craft

    yield make
    for thing in reversed(opened):
        (thing.close if isinstance(thing, MavlinkVehicle) else thing.stop)()


def test_handshake_discovers_the_autopilot(fly: Callable) -> None:
    emu, craft = fly()
    assert craft.target == (1, 1) and craft.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert all(craft.granted[name] for name in ("ATTITUDE", "LOCAL_POSITION_NED", "BATTERY_STATUS"))
    obs = craft.observe()
    assert obs.position is not None and obs.position[2] == pytest.approx(0.1, abs=0.01)  # on the floor
    assert obs.attitude[2] == pytest.approx(0.0, abs=0.01)  # facing the target wall (+x, east)
    assert obs.extras["battery_pct"] == pytest.approx(100) and not obs.extras["armed"]
    assert obs.frames == []  # --camera none


def test_telemetry_only_when_asked_then_at_the_rate() -> None:
    with MavlinkEmulator(MavlinkEmulatorConfig(port=0)) as emu:
        conn = mavutil.mavlink_connection(emu.url, source_system=255, dialect="ardupilotmega")
        try:
            def heard(seconds: float) -> Counter:
                counts, end = Counter(), time.monotonic() + seconds
                while (left := end - time.monotonic()) > 0:
                    msg = conn.recv_match(blocking=True, timeout=left)
                    if msg is not None:
                        counts[msg.get_type()] += 1
                return counts

            unasked = heard(1.2)
            assert set(unasked) == {"HEARTBEAT"}
            for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
                conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 100_000,
                                           0, 0, 0, 0, 0)
            heard(0.3)
            asked = heard(2.0)
            assert 16 <= asked["ATTITUDE"] <= 22 and 16 <= asked["GLOBAL_POSITION_INT"] <= 22
            assert asked["LOCAL_POSITION_NED"] == 0
        finally:
            conn.close()


def test_the_wait_for_the_prearm_checks_says_why_then_takeoff_and_velocity_setpoints(
        fly: Callable, caplog: pytest.LogCaptureFixture) -> None:
    emu, craft = fly(vehicle={"camera": "render", "camera_size": (80, 60)}, origin_s=0.4, arm_ready_s=4.0)
    with caplog.at_level("WARNING", logger="mghdata.vehicles.mavlink"):
        obs = craft.start_episode()
    waits = [r.getMessage() for r in caplog.records if "pre-arm checks" in r.getMessage()]
    assert waits and "PreArm: " in waits[0], caplog.text  # asked, so the autopilot says why (its origin, its position)
    assert not any("refused arming" in r.getMessage() for r in caplog.records)  # it waited rather than retried
    events = obs.extras["mavlink_events"]  # everything since the connection, for /mavlink/events
    assert {"mode", "arm", "statustext"} <= {e["type"] for e in events}
    assert emu.armed and emu.mode == 4
    assert obs.position[2] >= 0.95 * 1.0 + 0.1
    assert obs.frames and obs.frames[0].image.shape == (60, 80, 3)
    start = obs.position
    for _ in range(10):  # 2 s forward and up
        craft.command(np.array([0.0, 0.6, 0.3, 0.0]))
        obs = craft.observe()
    moved = obs.position - start
    assert moved[0] > 0.8 and moved[2] > 0.2 and abs(moved[1]) < 0.2
    assert obs.state[0] > 0.5  # forward in the body frame
    craft.land()
    assert not emu.armed and emu.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_a_mode_change_lost_while_the_autopilot_boots_is_asked_for_again(
        fly: Callable, caplog: pytest.LogCaptureFixture) -> None:
    emu, craft = fly(boot_s=2.0, arm_ready_s=3.0)  # SITL shows GUIDED in its first moments, then boots into STABILIZE
    with caplog.at_level("WARNING", logger="mghdata.vehicles.mavlink"):
        craft.start_episode()
    assert "left GUIDED (now STABILIZE): asking again" in caplog.text
    assert emu.mode == 4 and emu.armed


def test_each_episode_starts_at_the_episode_start_facing_the_target(fly: Callable) -> None:
    _, craft = fly()
    goal = np.array(craft.config.episode_start)
    obs = craft.start_episode()
    assert np.linalg.norm(obs.position - goal) < 0.2 and abs(obs.attitude[2]) < np.radians(12)
    for _ in range(8):  # 1.6 s right, down and turning clockwise
        craft.command(np.array([0.8, 0.0, -0.3, 0.6]))
        obs = craft.observe()
    assert obs.position[1] < goal[1] - 0.5 and obs.attitude[2] < -np.radians(30)
    craft.end_episode()
    obs = craft.start_episode()
    assert np.linalg.norm(obs.position - goal) < 0.2 and abs(obs.attitude[2]) < np.radians(12)


def test_without_an_episode_start_an_episode_starts_where_the_vehicle_is(fly: Callable) -> None:
    _, craft = fly(vehicle={"episode_start": None})
    obs = craft.start_episode()
    assert obs.position[:2] == pytest.approx([0.5, 0.0], abs=0.05)  # above home, where it took off
    for _ in range(5):
        craft.command(np.array([0.0, 0.8, 0.0, 0.0]))
        obs = craft.observe()
    craft.end_episode()
    assert craft.start_episode().position[0] > obs.position[0] - 0.1


def test_the_recorder_logs_a_guarded_flight_with_the_rendered_camera(fly: Callable, tmp_path) -> None:
    _, craft = fly(vehicle={"camera": "render", "camera_size": (80, 60)})
    path = tmp_path / "mavlink.mcap"
    summary = record(guarded(craft), RandomPilot(), path, RecordBudget(samples=6, max_steps=6), seed=1,
                     source="mavlink", progress=False)
    assert summary.samples == 6
    messages = list(FlightLogReader(path).messages())
    topics = Counter(m.topic for m in messages)
    assert topics["/pilot/action"] == 6 and topics["/vehicle/pose"] == 7
    assert topics["/camera/image"] > 7  # rendered at 15 fps on the camera's thread, ticks at 5 Hz
    events = [m.json() for m in messages if m.topic == "/mavlink/events"]
    assert {"mode", "arm"} <= {e["type"] for e in events}  # its own words, on their own topic
    assert not any("extras" in m.json() and "mavlink_events" in m.json()["extras"]
                   for m in messages if m.topic == "/vehicle/state")


def test_bad_bytes_are_counted_and_skipped(fly: Callable) -> None:
    emu, craft = fly()
    good = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(mavlink.MAVLink(None, 1, 1))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for raw in (b"\x00garbage\x17" * 3, good[:7], bytes(bad_crc)):
        emu.inject(raw)
    time.sleep(1.2)
    assert craft.bad_data >= 3
    assert craft.observe().extras["bad_data"] == craft.bad_data  # and the link is still up


def test_no_autopilot_is_an_error_naming_the_address() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(VehicleError, match=f"127.0.0.1:{port}"):
        MavlinkVehicle(MavlinkConfig(url=f"tcp:127.0.0.1:{port}", connect_timeout_s=1))


def test_a_lost_link_is_noticed(fly: Callable) -> None:
    emu, craft = fly(drop_after_s=1.0)
    craft.observe()
    time.sleep(2.0)
    with pytest.raises(VehicleError, match="lost the link.*nothing heard"):
        craft.observe()


def test_a_ground_station_the_mavproxy_way() -> None:
    """REQUEST_DATA_STREAM, the SET_MODE message and mavutil's own helpers, as MAVProxy uses them."""
    with MavlinkEmulator(MavlinkEmulatorConfig(port=0)) as emu:
        conn = mavutil.mavlink_connection(emu.url, source_system=255, dialect="ardupilotmega")
        try:
            assert conn.wait_heartbeat(timeout=3) is not None
            conn.target_system, conn.target_component = 1, 1
            conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
            assert conn.recv_match(type="SYS_STATUS", blocking=True, timeout=2) is not None
            conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack.command == mavlink.MAVLINK_MSG_ID_SET_MODE and ack.result == mavlink.MAV_RESULT_ACCEPTED
            conn.arducopter_arm()
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            heartbeat = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            assert mavutil.mode_string_v10(heartbeat) == "GUIDED" and conn.motors_armed()
        finally:
            conn.close()


def test_record_source_mavlink_from_the_command_line(tmp_path) -> None:
    from typer.testing import CliRunner

    from mghdata.cli import app

    path = tmp_path / "cli.mcap"
    with MavlinkEmulator(MavlinkEmulatorConfig(port=0)) as emu:
        result = CliRunner().invoke(app, ["record", "--source", "mavlink", "--mavlink-url", emu.url, "--pilot",
                                          "random", "--samples", "3", "--max-steps", "3", "--camera-size", "80x60",
                                          "-o", str(path)])
    assert result.exit_code == 0, result.output
    topics = Counter(m.topic for m in FlightLogReader(path).messages())
    assert topics["/pilot/action"] == 3 and topics["/camera/image"] > 4


def test_a_px4_over_udp_flies_an_episode_in_offboard_and_lands(fly: Callable) -> None:
    emu, craft = fly(autopilot="px4", arm_ready_s=2.0)  # arming refused once: set-points must keep streaming
    assert craft.config.url == f"udpin:127.0.0.1:{emu.config.client_port}"  # the client listens, as for PX4 SITL
    assert craft.autopilot == mavlink.MAV_AUTOPILOT_PX4 and craft.target == (1, 1)
    assert emu.peer == ("127.0.0.1", emu.config.client_port)  # answered where the client sends from
    obs = craft.start_episode()  # set-points stream, OFFBOARD, arm (retried), climb, fly to the episode start
    assert emu.armed and emu.mode == PX4_OFFBOARD and emu.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert any("Arming denied" in text or text.startswith("PreArm:") for text in craft.status_texts)
    assert np.linalg.norm(obs.position - np.array(craft.config.episode_start)) < 0.2  # 1 m up, 0.5 m ahead
    for _ in range(8):
        craft.command(np.array([0.0, 0.6, 0.0, 0.0]))
        obs = craft.observe()
    assert obs.position[0] > craft.config.episode_start[0] + 0.5
    assert emu.mode == PX4_OFFBOARD  # set-points at the control rate keep OFFBOARD fed
    craft.land()
    assert not emu.armed and emu.mode == emu.flavour.modes["AUTO.LAND"]
    assert emu.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND and emu.foreign_packets == 0


def test_a_px4_refuses_offboard_without_set_points_and_falls_back_when_they_stop(fly: Callable) -> None:
    with MavlinkEmulator(px4()) as emu:
        conn = mavutil.mavlink_connection(emu.url, source_system=255, dialect="ardupilotmega")  # plain udpin
        try:
            heartbeat = conn.wait_heartbeat(timeout=3)
            assert heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 and mavutil.mode_string_v10(heartbeat) == "MANUAL"

            def set_mode(main: int) -> int:
                conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                           mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, 0, 0, 0, 0, 0)
                return conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2).result

            assert set_mode(6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # OFFBOARD, no set-points yet
            for _ in range(5):  # a stream at 10 Hz makes OFFBOARD available
                conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x05C7, 0, 0, 0,
                                                            0, 0, 0, 0, 0, 0, 0, 0)
                time.sleep(0.1)
            assert set_mode(6) == mavlink.MAV_RESULT_ACCEPTED
            heartbeat = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            assert heartbeat.custom_mode == PX4_OFFBOARD and mavutil.mode_string_v10(heartbeat) == "OFFBOARD"
        finally:
            conn.close()
    emu, craft = fly(autopilot="px4")
    craft.start_episode()
    assert wait_until(lambda: emu.mode != PX4_OFFBOARD)  # no set-points for over 0.5 s: PX4's offboard loss
    assert emu.mode == emu.flavour.modes["AUTO.LOITER"] and emu.armed
    assert wait_until(lambda: any("no offboard" in text for text in craft.status_texts))


def test_a_px4_ignores_datagrams_from_another_host_and_answers_its_client_where_it_sends_from() -> None:
    arm = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0,
                                               0).pack(mavlink.MAVLink(None, 255, 190))
    with MavlinkEmulator(px4()) as emu, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        try:
            stranger.bind(("127.0.0.2", 0))  # loopback too on Linux, but not the client's host
        except OSError as exc:
            pytest.skip(f"no second loopback address here: {exc}")
        stranger.sendto(arm, ("127.0.0.1", emu.port))
        assert wait_until(lambda: emu.foreign_packets == 1)
        assert not emu.armed and emu.messages_received == 0 and emu.peer == ("127.0.0.1", emu.config.client_port)
        client.bind(("127.0.0.1", 0))  # the client's host, from a port other than the configured one
        client.settimeout(5.0)
        client.sendto(arm, ("127.0.0.1", emu.port))
        assert wait_until(lambda: emu.armed)
        assert emu.peer == client.getsockname()
        parser = mavlink.MAVLink(None)
        while (ack := next((m for m in parser.parse_buffer(client.recv(65535)) or []
                            if m.get_type() == "COMMAND_ACK"), None)) is None:
            pass
        assert ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == mavlink.MAV_RESULT_ACCEPTED
        stranger.settimeout(0.3)
        with pytest.raises(TimeoutError):
            stranger.recv(65535)  # nothing ever went to the stranger


def test_the_px4_emulator_refuses_a_wildcard_client_and_the_wrong_transport() -> None:
    from typer.testing import CliRunner

    from mghdata.cli import app
    from mghdata.errors import BadArgumentError

    with pytest.raises(BadArgumentError, match="client_host"):
        MavlinkEmulatorConfig(autopilot="px4", client_host="0.0.0.0")
    result = CliRunner().invoke(app, ["emulate", "mavlink", "--autopilot", "px4", "--url", "tcp:127.0.0.1:5760"])
    assert isinstance(result.exception, BadArgumentError) and "udp:127.0.0.1:14580" in str(result.exception)


def test_a_link_lost_mid_recording_is_logged_and_the_file_stays_valid(fly: Callable, tmp_path) -> None:
    _, craft = fly(vehicle={"camera": "render", "camera_size": (80, 60)}, drop_after_s=4.0)
    path = tmp_path / "dropped.mcap"
    with pytest.raises(LinkLostError, match="lost the link"):
        record(guarded(craft), RandomPilot(), path, RecordBudget(duration=30), seed=1, source="mavlink",
               progress=False)
    messages = list(FlightLogReader(path).messages())
    assert sum(m.topic == "/pilot/action" for m in messages) >= 3
    events = [m.json() for m in messages if m.topic == "/safety/events"]
    assert events[-1]["event"] == "link_lost" and "nothing heard" in events[-1]["detail"]["error"]
    ends = [m.json() for m in messages if m.topic == "/episode" and m.json()["event"] == "end"]
    assert ends[-1]["outcome"] == "link_lost"
    assert validate(path) == []  # its last action has no observation, and that is allowed after a lost link
