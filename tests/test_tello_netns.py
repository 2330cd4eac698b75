"""The Tello source as on a Tello's own Wi-Fi: the emulator at 192.168.10.1 in a "drone" network namespace, the
client in a "laptop" namespace at 192.168.10.2, joined by a veth pair; the SDK's real address and ports, no
loopback special case. Flown by our recorder with its defaults, and by djitellopy, the third-party client
(installed without its dependencies by ``make install``: it would replace the headless OpenCV)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from netns import NetworkNamespace, link, namespace_or_skip

from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_CAMERA, TOPIC_EPISODE, TOPIC_VIDEO
from mghdata.vehicles.tello import TelloConfig, TelloVehicle

TELLO, LAPTOP, STRANGER = "192.168.10.1", "192.168.10.2", "192.168.10.3"


@pytest.fixture
def wifi() -> Iterator[tuple[NetworkNamespace, NetworkNamespace]]:
    """The laptop's namespace and the drone's, with an emulated Tello on the drone's end of the Wi-Fi."""
    laptop = namespace_or_skip()
    drone = NetworkNamespace()
    emulator = None
    try:
        link(laptop, drone, LAPTOP, TELLO)
        emulator = drone.popen([sys.executable, "-m", "mghdata.cli", "emulate", "tello", "--host", TELLO,
                                "--camera-size", "320x240"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert "Tello emulator on" in emulator.stdout.readline()
        yield laptop, drone
    finally:
        if emulator is not None:
            emulator.terminate()
            emulator.communicate(timeout=30)
        drone.close()
        laptop.close()


@pytest.fixture
def laptop(wifi: tuple[NetworkNamespace, NetworkNamespace]) -> NetworkNamespace:
    return wifi[0]


def test_the_recorder_with_its_defaults_flies_the_tello_on_its_wifi(laptop: NetworkNamespace, tmp_path: Path) -> None:
    out = tmp_path / "tello.mcap"
    done = laptop.run([sys.executable, "-m", "mghdata.cli", "record", "--source", "tello", "--pilot", "expert",
                       "--episodes", "2", "--seed", "1", "-o", out], timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    counts = Counter(msg.topic for msg in FlightLogReader(out).messages())
    assert counts[TOPIC_VIDEO] > 10 and counts[TOPIC_CAMERA] > 10, counts
    ends = [m.json() for m in FlightLogReader(out).messages([TOPIC_EPISODE]) if m.json()["event"] == "end"]
    assert len(ends) == 2
    assert FlightLogReader(out).recording()["tello"]["host"] == TELLO


DJITELLOPY_FLIGHT = """
import json, time
from djitellopy import Tello
tello = Tello()  # its defaults: 192.168.10.1, commands from port 8889, state on 8890, video on 11111
tello.connect()
battery = tello.get_battery()
tello.streamon()
reader = tello.get_frame_read()
deadline = time.time() + 30
while (reader.frame is None or not reader.frame.any()) and time.time() < deadline:
    time.sleep(0.1)
frame = reader.frame.shape
tello.takeoff()
for _ in range(10):
    tello.send_rc_control(0, 50, 0, 0)
    time.sleep(0.1)
tello.send_rc_control(0, 0, 0, 0)
height = tello.get_height()
tello.land()
tello.streamoff()
reader.stop()
print(json.dumps({"battery": battery, "frame": frame, "height": height, "landed": not tello.is_flying}))
tello.end()
"""


def test_djitellopy_flies_the_emulated_tello_at_its_own_address(laptop: NetworkNamespace) -> None:
    pytest.importorskip("djitellopy", reason="djitellopy is installed by `make install` (pip --no-deps)")
    done = laptop.run([sys.executable, "-c", DJITELLOPY_FLIGHT], timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    flight = json.loads(done.stdout.strip().splitlines()[-1])
    assert 0 < flight["battery"] <= 100
    assert flight["frame"][:2] == [240, 320]
    assert flight["height"] > 30 and flight["landed"], flight


FORGER = f"""
import socket, time
state = b"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:60;temph:62;tof:250;h:250;bat:3;baro:0.0;time:0;" \
        b"agx:0;agy:0;agz:-1000;\\r\\n"
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
    sock.bind(("{STRANGER}", 8889))  # even the Tello's own port: only the address tells it apart
    deadline = time.time() + 60
    while time.time() < deadline:
        sock.sendto(state, ("{LAPTOP}", 8890))        # 3 % battery at 2.5 m: the guard would land it
        sock.sendto(b"\\x00\\x00\\x01\\x65" + bytes(500), ("{LAPTOP}", 11111))  # a forged IDR slice
        time.sleep(0.02)
"""


def fly_beside_a_forger() -> dict:
    with TelloVehicle(TelloConfig()) as tello:  # the defaults: 192.168.10.1, state on 8890, video on 11111
        obs = tello.start_episode()
        batteries, heights = [], []
        for _ in range(10):
            tello.command(np.zeros(4))
            obs = tello.observe()
            batteries.append(obs.extras["battery_pct"])
            heights.append(obs.extras["height_m"])
        return {"foreign": tello.foreign_datagrams, "batteries": batteries, "heights": heights,
                "video_errors": tello.video_decode_errors, "frames": len(obs.frames)}


def test_state_and_video_from_another_host_are_dropped(wifi: tuple[NetworkNamespace, NetworkNamespace]) -> None:
    laptop, drone = wifi
    drone.run(["ip", "addr", "add", f"{STRANGER}/24", "dev", "veth1"], check=True)  # another host on the Wi-Fi
    forger = drone.popen([sys.executable, "-c", FORGER], stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(0.5)
        assert forger.poll() is None, forger.stderr.read()
        flight = laptop.call(fly_beside_a_forger, timeout=120)
    finally:
        forger.kill()
        forger.communicate(timeout=10)
    assert flight["foreign"] > 50, flight  # heard, and dropped
    assert min(flight["batteries"]) > 50 and max(flight["heights"]) < 2.0, flight  # the Tello's own state only
    assert flight["video_errors"] == 0 and flight["frames"] > 0, flight
