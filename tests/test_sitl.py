"""The MAVLink source against a real autopilot: ArduPilot's ArduCopter SITL, in a private network namespace.

One SITL serves the module (it takes about 40 s to pass its pre-arm checks), flown in turn by: the recorder's
command line with the expert through the safety guard, the guard landing it at the geofence, and a recording
whose autopilot is killed in flight (the last test: it ends the SITL). Skipped, with the reason, where the SITL
binary is absent (``MGHDATA_SITL_DIR``, or ``../shared/sitl`` beside the checkout) or namespaces are refused.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from netns import NetworkNamespace, namespace_or_skip

from mghdata.errors import LinkLostError
from mghdata.log.mavlink_events import TOPIC_EVENTS
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_CAMERA, TOPIC_DETECTION, TOPIC_EPISODE, TOPIC_POSE, TOPIC_SAFETY_EVENTS
from mghdata.quadroom.pilots import ExpertPilot, Pilot
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.guard import SafetyGuard
from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle

URL = "tcp:127.0.0.1:5760"


def sitl_dir() -> Path | None:
    candidates = [os.environ.get("MGHDATA_SITL_DIR"), Path(__file__).resolve().parents[2] / "shared" / "sitl",
                  "/work/shared/sitl"]
    return next((Path(c) for c in candidates if c and (Path(c) / "arducopter").is_file()), None)


class Sitl:
    """ArduCopter SITL running in ``netns``, its working files (eeprom.bin, logs/) in ``work``."""

    def __init__(self, netns: NetworkNamespace, binary_dir: Path, work: Path) -> None:
        self.netns, self.log = netns, (work / "sitl.log").open("w")
        self.process = netns.popen([binary_dir / "arducopter", "--model", "+", "--speedup", "1", "-I0",
                                    "--defaults", binary_dir / "copter.parm", "--serial0", "tcp:5760",
                                    "--serial1", "none", "--serial2", "none"],
                                   cwd=work, stdout=self.log, stderr=subprocess.STDOUT)

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        self.log.close()


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sitl]:
    binary_dir = sitl_dir()
    if binary_dir is None:
        pytest.skip("no ArduCopter SITL binary (set MGHDATA_SITL_DIR to the folder with arducopter, copter.parm)")
    netns = namespace_or_skip()
    running = Sitl(netns, binary_dir, tmp_path_factory.mktemp("sitl"))
    yield running
    running.kill()
    netns.close()


def topics(path: Path) -> dict[str, list[dict]]:
    """The log's JSON messages by topic (images and poses as counts of empty dicts)."""
    found: dict[str, list[dict]] = {}
    for msg in FlightLogReader(path).messages():
        found.setdefault(msg.topic, []).append(msg.json() if msg.encoding == "json" else {})
    return found


def test_the_recorder_flies_the_expert_through_the_guard_and_says_why_sitl_waits(sitl: Sitl, tmp_path: Path) -> None:
    out = tmp_path / "sitl.mcap"
    done = sitl.netns.run([sys.executable, "-m", "mghdata.cli", "record", "--source", "mavlink", "--mavlink-url", URL,
                           "--camera", "render", "--pilot", "expert", "--episodes", "3",
                           "--seed", "1", "-o", out], timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    # A fresh SITL fails its pre-arm checks for ~40 s: the wait is printed with the autopilot's own reason.
    assert "pre-arm checks" in done.stderr and "PreArm:" in done.stderr, done.stderr[-3000:]
    log = topics(out)
    ends = [m for m in log[TOPIC_EPISODE] if m["event"] == "end"]
    guard_events = log.get(TOPIC_SAFETY_EVENTS, [])
    assert len(ends) == 3, (ends, guard_events)
    # The expert closes on the marker (about 0.15 of the frame at the start). In SITL it ends inside the success
    # band (0.9 +- 0.1, centred) in about a third of its episodes (ArduPilot's velocity loop lags more than the
    # QuadRoom's and the servo overshoots near the wall), so the test asks for the approach, not the success.
    closest = max(m["size"] for m in log[TOPIC_DETECTION] if m["visible"])
    assert closest > 0.45, (closest, ends, guard_events)
    assert len(log[TOPIC_CAMERA]) > 20 and len(log[TOPIC_POSE]) > 20
    kinds = Counter(m["type"] for m in log[TOPIC_EVENTS])
    assert kinds["arm"] >= 1 and kinds["statustext"] >= 1 and kinds["mode"] >= 1, kinds
    # The expert's lapses (seed 1: six steps of full stick at the start of episode 0) can carry it through the
    # fence in SITL; the guard then lands it and the next episode takes off again.
    assert not any(m["event"] == "watchdog" for m in guard_events), guard_events
    for event in (m for m in guard_events if m["event"] == "geofence"):
        assert event["detail"]["response"] == "land" and ends[event["episode"]]["outcome"] == "safety", guard_events
    assert FlightLogReader(out).recording()["autopilot"] == 3  # MAV_AUTOPILOT_ARDUPILOTMEGA


def fly_through_the_fence() -> dict:
    vehicle = MavlinkVehicle(MavlinkConfig(url=URL, camera="none"))
    guard = SafetyGuard(vehicle)
    try:
        obs = guard.start_episode()
        events = []
        for _ in range(100):  # full forward stick: the fence's far side is 1.7 m away
            guard.command(np.array([0.0, 1.0, 0.0, 0.0]))
            obs = guard.observe()
            events += obs.extras.get("safety_events", [])
            if guard.landed_by is not None:
                break
        return {"landed_by": guard.landed_by, "events": events, "armed": vehicle._armed(),
                "flying": vehicle.flying, "altitude": vehicle._altitude()}
    finally:
        guard.close()


def test_a_geofence_breach_in_sitl_lands_it(sitl: Sitl) -> None:
    result = sitl.netns.call(fly_through_the_fence, timeout=240)
    assert result["landed_by"] == "geofence", result
    fence = next(e for e in result["events"] if e["event"] == "geofence")
    assert fence["detail"]["position"][0] > fence["detail"]["fence_max"][0]
    assert not result["armed"] and not result["flying"] and result["altitude"] < 0.3, result


class KillsTheAutopilot(Pilot):
    """The expert, until its ``after``-th action: then the autopilot process dies under it."""

    name = "expert"

    def __init__(self, sitl: Sitl, after: int) -> None:
        self.expert, self.sitl, self.after, self.acted = ExpertPilot(), sitl, after, 0

    def reset(self, seed: int | None = None) -> None:
        self.expert.reset(seed)

    def act(self, obs: object) -> np.ndarray:
        self.acted += 1
        if self.acted == self.after:
            self.sitl.process.kill()
        return self.expert.act(obs)


def record_until_killed(sitl: Sitl, out: Path) -> str:
    vehicle = SafetyGuard(MavlinkVehicle(MavlinkConfig(url=URL, camera="render", camera_size=(80, 60))))
    try:
        record(vehicle, KillsTheAutopilot(sitl, after=8), out, RecordBudget(episodes=3), seed=2,
               source="mavlink", progress=False)
    except LinkLostError as exc:
        return str(exc)
    finally:
        vehicle.close()
    return "no error"


def test_killing_sitl_in_flight_ends_the_episode_as_link_lost_and_the_log_reads(sitl: Sitl, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    error = sitl.netns.call(record_until_killed, sitl, out, timeout=240)
    assert "lost the link" in error
    log = topics(out)
    assert [m["outcome"] for m in log[TOPIC_EPISODE] if m["event"] == "end"] == ["link_lost"]
    assert any(m["event"] == "link_lost" for m in log[TOPIC_SAFETY_EVENTS])
    assert len(log[TOPIC_CAMERA]) >= 8
