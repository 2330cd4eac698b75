"""The MAVLink vehicle against the MAVLink emulator on loopback: pymavlink on both sides, real TCP, free ports."""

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


@pytest.fixture
def fly() -> Iterator[Callable[..., tuple[MavlinkEmulator, MavlinkVehicle]]]:
    """``fly(vehicle={...}, **emulator_fields)``: a started emulator, a vehicle connected to it; both closed after."""
    opened: list = []

    def make(vehicle: dict | None = None, **emulator: object) -> tuple[MavlinkEmulator, MavlinkVehicle]:
        emu = MavlinkEmulator(replace(MavlinkEmulatorConfig(port=0, seed=0), **emulator)).start()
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


def test_arming_refused_until_ready_then_takeoff_and_velocity_setpoints(fly: Callable) -> None:
    emu, craft = fly(vehicle={"camera": "render", "camera_size": (80, 60)}, origin_s=0.4, arm_ready_s=1.2)
    obs = craft.start_episode()
    assert any(text.startswith("PreArm:") for text in craft.status_texts)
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
    topics = Counter(m.topic for m in FlightLogReader(path).messages())
    assert topics["/pilot/action"] == 6 and topics["/camera/image"] == 7 and topics["/vehicle/pose"] == 7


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
    began = time.monotonic()
    with pytest.raises(VehicleError, match=f"127.0.0.1:{port}"):
        MavlinkVehicle(MavlinkConfig(url=f"tcp:127.0.0.1:{port}", connect_timeout_s=1))
    assert time.monotonic() - began < 3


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
    assert topics["/pilot/action"] == 3 and topics["/camera/image"] == 4


def test_a_px4_flies_in_offboard_and_lands(fly: Callable) -> None:
    emu, craft = fly(autopilot="px4", arm_ready_s=2.0)  # arming refused once: set-points must keep streaming
    assert craft.autopilot == mavlink.MAV_AUTOPILOT_PX4
    obs = craft.start_episode()  # set-points stream, OFFBOARD, arm (retried), climb, fly to the episode start
    assert emu.armed and emu.mode == PX4_OFFBOARD
    assert np.linalg.norm(obs.position - np.array(craft.config.episode_start)) < 0.2
    for _ in range(8):
        craft.command(np.array([0.0, 0.6, 0.0, 0.0]))
        obs = craft.observe()
    assert obs.position[0] > craft.config.episode_start[0] + 0.5
    craft.land()
    assert not emu.armed and emu.mode == emu.flavour.modes["AUTO.LAND"]


def test_a_px4_refuses_offboard_without_set_points_and_falls_back_when_they_stop(fly: Callable) -> None:
    with MavlinkEmulator(MavlinkEmulatorConfig(port=0, autopilot="px4")) as emu:
        conn = mavutil.mavlink_connection(emu.url, source_system=255, dialect="ardupilotmega")
        try:
            heartbeat = conn.wait_heartbeat(timeout=3)
            assert heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 and mavutil.mode_string_v10(heartbeat) == "MANUAL"
            conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        finally:
            conn.close()
    emu, craft = fly(autopilot="px4")
    craft.start_episode()
    time.sleep(1.5)  # no set-points: PX4's offboard-loss failsafe
    assert emu.mode == emu.flavour.modes["AUTO.LOITER"] and emu.armed
    assert any("no offboard" in text for text in craft.status_texts)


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
