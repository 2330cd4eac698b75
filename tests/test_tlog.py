"""MAVLink telemetry logs (.tlog) into MCAP: real third-party logs, damaged copies, and synthetic MAVLink 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_cli import assert_one_line_error, run

from conftest import shared_data
from mghdata.log.reader import FlightLogReader
from mghdata.log.tlog import TOPIC_EVENTS, TlogImport, import_tlog, ned_to_enu
from mghdata.log.writer import quaternion_from_rpy

SAMPLES = ("dronekit_flight.tlog", "dronekit_log_upload_test.tlog")


def pymavlink_counts(path: Path) -> Counter:
    """Message counts as pymavlink's own tlog reader sees them (its BAD_DATA is what we skip)."""
    conn = mavutil.mavlink_connection(str(path))
    counts: Counter = Counter()
    while (msg := conn.recv_match()) is not None:
        counts[msg.get_type()] += 1
    conn.close()
    del counts["BAD_DATA"]
    return counts


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, TlogImport]]:
    """Each shared sample and its import, done once."""
    out = tmp_path_factory.mktemp("tlog")
    return {name: (shared_data("mavlink", name), import_tlog(shared_data("mavlink", name), out / f"{name}.mcap"))
            for name in SAMPLES}


@pytest.mark.parametrize("name", SAMPLES)
def test_counts_match_pymavlink(imported: dict, name: str) -> None:
    source, result = imported[name]
    for kind in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"):
        assert result.counts[kind] > 0, kind
    assert result.counts == dict(pymavlink_counts(source))
    assert result.messages == sum(result.counts.values())
    # Both samples were cut off mid-packet (at a multiple of 4 KiB).
    assert result.truncated and result.skipped_bytes > 0


def test_measured_counts(imported: dict) -> None:
    flight, upload = imported["dronekit_flight.tlog"][1], imported["dronekit_log_upload_test.tlog"][1]
    assert (flight.messages, len(flight.counts), flight.counts["ATTITUDE"]) == (75_477, 35, 2_829)
    assert round(flight.duration_s) == 1377 and flight.skipped_bytes == 27_613  # old-definition packets, bad CRC
    assert (upload.messages, len(upload.counts), upload.skipped_bytes) == (417, 19, 11)


@pytest.mark.parametrize("name", SAMPLES)
def test_mcap_reads_back(imported: dict, name: str) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    _, result = imported[name]
    reader = FlightLogReader(result.path)
    topics: Counter = Counter()
    times, checked = [], set()
    for msg in reader.messages():
        topics[msg.topic] += 1
        times.append(msg.log_time_ns)
        if msg.topic.startswith("/mavlink/") and msg.topic != TOPIC_EVENTS:
            body = msg.json()
            assert msg.schema_name == f"mghdata.mavlink.{msg.topic.removeprefix('/mavlink/')}"
            assert {"sysid", "compid"} <= body.keys()
            if msg.topic not in checked:  # one message of each type against the schema made for it
                schema = next(s for s in reader.schemas.values() if s.name == msg.schema_name)
                jsonschema.validate(body, json.loads(schema.data))
                checked.add(msg.topic)
    assert {t.removeprefix("/mavlink/"): n for t, n in topics.items()
            if t not in (TOPIC_EVENTS, "/vehicle/pose")} == result.counts
    assert topics["/vehicle/pose"] == result.poses and topics[TOPIC_EVENTS] == result.events
    assert times == sorted(times) and times[0] > 1_300_000_000 * 10**9  # UNIX time in ns
    recording = reader.recording()
    assert recording["source"] == "tlog" and recording["input"] == name
    assert recording["message_counts"] == result.counts and recording["autopilot"] == "ardupilotmega"
    assert recording["vehicle"] == {"dronekit_flight.tlog": "quadrotor"}.get(name, "fixed_wing")


def test_info_on_an_imported_log(capsys: pytest.CaptureFixture, imported: dict) -> None:
    code, out, _ = run(capsys, "info", str(imported["dronekit_flight.tlog"][1].path))
    assert code == 0 and "/mavlink/ATTITUDE" in out and "mghdata.mavlink.ATTITUDE" in out and "tlog" in out


def test_events_and_poses_of_the_flight(imported: dict) -> None:
    reader = FlightLogReader(imported["dronekit_flight.tlog"][1].path)
    events = [m.json() for m in reader.messages([TOPIC_EVENTS])]
    kinds = Counter(e["type"] for e in events)
    assert kinds["arm"] > 0 and kinds["disarm"] > 0 and kinds["statustext"] == 25
    assert {"AUTO", "LOITER", "RTL", "STABILIZE"} <= {e["mode"] for e in events if e["type"] == "mode"}
    assert events[0] == {"type": "mode", "sysid": 1, "compid": 1, "mode": "STABILIZE", "previous_mode": None,
                         "armed": False}
    assert all(e["sysid"] == 1 for e in events)  # the ground station's heartbeats are no vehicle's
    positions = []
    for msg in reader.messages(["/vehicle/pose"]):
        pose = PoseInFrame()
        pose.ParseFromString(msg.data)
        positions.append((pose.pose.position.x, pose.pose.position.y, pose.pose.position.z))
    positions = np.array(positions)
    assert len(positions) > 2000
    assert np.abs(positions[:, :2]).max() < 200 and -5 < positions[:, 2].min() and positions[:, 2].max() < 20


def test_upload_log_starts_armed_in_manual(imported: dict) -> None:
    events = [m.json() for m in FlightLogReader(imported["dronekit_log_upload_test.tlog"][1].path)
              .messages([TOPIC_EVENTS])]
    assert events == [{"type": "mode", "sysid": 1, "compid": 1, "mode": "MANUAL", "previous_mode": None,
                       "armed": True}]
    assert imported["dronekit_log_upload_test.tlog"][1].poses == 0  # no GPS fix, no local position


def test_truncated_copy_keeps_the_complete_prefix(tmp_path: Path) -> None:
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(shared_data("mavlink", "dronekit_flight.tlog").read_bytes()[:200_003])
    result = import_tlog(cut, tmp_path / "cut.mcap")
    assert result.truncated and result.skipped_bytes > 0
    assert result.counts == dict(pymavlink_counts(cut))
    assert 2_000 < result.messages < 10_000


def _record(t_us: int, msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bytes:
    return t_us.to_bytes(8, "big") + msg.pack(mav)


def test_synthetic_mavlink2_log(tmp_path: Path) -> None:
    """MAVLink 2 framing, resynchronising after junk and a damaged time, NaN, mode names, the NED -> ENU pose."""
    vehicle = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    copter, apm = mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    custom, armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    t0 = 1_700_000_000_000_000
    junk = bytes(range(1, 40))  # no 0xFD/0xFE: nothing in it can pass for a packet
    bad_time = b"\xff" * 8 + vehicle.attitude_encode(0, 1.0, 1.0, 1.0, 0, 0, 0).pack(vehicle)  # beyond uint64 ns
    data = b"".join([
        _record(t0, gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), gcs),
        _record(t0 + 1, vehicle.heartbeat_encode(copter, apm, custom, 4, 3, 3), vehicle),  # GUIDED
        junk,
        _record(t0 + 2, vehicle.local_position_ned_encode(0, 1.0, 2.0, -3.0, 0, 0, math.nan), vehicle),
        _record(t0 + 3, vehicle.attitude_encode(0, 0.0, 0.0, 0.0, 0, 0, 0), vehicle),
        bad_time,
        _record(t0 + 4, vehicle.heartbeat_encode(copter, apm, custom | armed, 4, 4, 3), vehicle),
        _record(t0 + 5, vehicle.heartbeat_encode(copter, apm, custom | armed, 9, 4, 3), vehicle),  # LAND
        _record(t0 + 6, vehicle.statustext_encode(mavlink.MAV_SEVERITY_WARNING, b"hello", 0, 0), vehicle),
    ])
    (tmp_path / "v2.tlog").write_bytes(data + data[:20])  # and a record cut off inside its packet
    result = import_tlog(tmp_path / "v2.tlog", tmp_path / "v2.mcap")
    assert result.counts == {"HEARTBEAT": 4, "LOCAL_POSITION_NED": 1, "ATTITUDE": 1, "STATUSTEXT": 1}
    assert result.skipped_bytes == len(junk) + len(bad_time) + 20 and result.truncated
    reader = FlightLogReader(result.path)
    local = next(reader.messages(["/mavlink/LOCAL_POSITION_NED"]))
    assert local.log_time_ns == (t0 + 2) * 1000
    assert local.json() == {"time_boot_ms": 0, "x": 1.0, "y": 2.0, "z": -3.0, "vx": 0.0, "vy": 0.0, "vz": None,
                            "sysid": 7, "compid": 1}
    events = [(e["type"], e.get("mode"), e.get("text")) for e in (m.json() for m in reader.messages([TOPIC_EVENTS]))]
    assert events == [("mode", "GUIDED", None), ("arm", "GUIDED", None), ("mode", "LAND", None),
                      ("statustext", None, "hello")]
    pose = PoseInFrame()
    pose.ParseFromString(next(reader.messages(["/vehicle/pose"])).data)
    p, q = pose.pose.position, pose.pose.orientation
    assert (p.x, p.y, p.z) == (2.0, 1.0, 3.0)  # east, north, up
    assert np.allclose((q.x, q.y, q.z, q.w), (0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)))  # facing north
    assert reader.recording()["sysid"] == 7


def _rotation(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_ned_to_enu_is_the_change_of_frames() -> None:
    """R_enu_flu = T R_ned_frd T' with T swapping north/east and flipping down, T' flipping y and z."""
    ned_to_enu_axes, flu_to_frd = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]]), np.diag([1, -1, -1])
    for rpy in np.random.default_rng(0).uniform(-3, 3, (20, 3)):
        position, enu_rpy = ned_to_enu((1.0, 2.0, 3.0), tuple(rpy))
        assert position == (2.0, 1.0, -3.0)
        expected = ned_to_enu_axes @ _rotation(*quaternion_from_rpy(*rpy)) @ flu_to_frd
        assert np.allclose(_rotation(*quaternion_from_rpy(*enu_rpy)), expected)


def test_cli_happy_path(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    source, out = shared_data("mavlink", "dronekit_log_upload_test.tlog"), tmp_path / "upload.mcap"
    code, stdout, _ = run(capsys, "convert", str(source), "--to", "mcap", "-o", str(out))
    assert code == 0 and stdout.startswith("417 MAVLink messages of 19 types") and str(out) in stdout
    assert len(stdout.strip().splitlines()) == 1
    code, _, err = run(capsys, "convert", str(source), "--to", "mcap", "-o", str(out))
    assert_one_line_error(code, err, "exists", "--overwrite")
    assert run(capsys, "convert", str(source), "--to", "mcap", "-o", str(out), "--overwrite")[0] == 0
    code, _, err = run(capsys, "convert", str(source), "--to", "lerobot", "-o", str(tmp_path / "ds"))
    assert_one_line_error(code, err, "--to mcap")


def test_bad_inputs_are_one_line(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    (tmp_path / "empty.tlog").write_bytes(b"")
    png = tmp_path / "picture.tlog"
    png.write_bytes(shared_data("markers", "opencv_aruco", "marker23.png").read_bytes())
    for name, words in (("missing.tlog", ["no such file"]), ("empty.tlog", ["empty file"]),
                        ("picture.tlog", ["no MAVLink messages found"])):
        code, _, err = run(capsys, "convert", str(tmp_path / name), "--to", "mcap", "-o", str(tmp_path / "o.mcap"))
        assert_one_line_error(code, err, name, *words)
    assert not list(tmp_path.glob("*.mcap")) and not list(tmp_path.glob(".*partial"))


def test_garbage_in_a_real_process(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.tlog"
    garbage.write_bytes(np.random.default_rng(1).bytes(100_000))
    proc = subprocess.run([sys.executable, "-m", "mghdata.cli", "convert", str(garbage), "--to", "mcap", "-o",
                           str(tmp_path / "out.mcap")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"error: {garbage}: no MAVLink messages found in 100,000 bytes (not a telemetry log?)"
    assert not (tmp_path / "out.mcap").exists()
