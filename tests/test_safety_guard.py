"""The safety guard on the real simulator: every trigger fires, limits clamp, the recorder logs the events."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.validate import validate
from mghdata.errors import BadArgumentError, VehicleError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_EPISODE, TOPIC_SAFETY_EVENTS, TOPIC_STATE
from mghdata.quadroom.pilots import KeyboardPilot, Pilot
from mghdata.quadroom.room import CameraSpec, RoomSpec
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.base import Observation
from mghdata.vehicles.guard import BATTERY_KEY, SAFETY_EVENTS_KEY, SafetyConfig, SafetyGuard, guarded, room_fence
from mghdata.vehicles.sim import SimConfig, SimQuad

FORWARD = np.array([0.0, 0.5, 0.0, 0.0])
BACKWARD = -FORWARD  # 0.75 m/s towards the start wall: out of the fence a tick before it could touch the wall
TURN = np.array([0.0, 0.0, 0.0, 0.5])  # yaw only: stays in the room however long it is held


def _sim() -> SimQuad:
    return SimQuad(SimConfig(camera=CameraSpec(32, 24), camera_fps=5.0))


def _events(obs: Observation) -> list[str]:
    return [e["event"] for e in obs.extras.get(SAFETY_EVENTS_KEY, [])]


class LowBatteryQuad(SimQuad):
    """A simulator that reports a battery draining 4 % a tick from 30 %, as a real vehicle would."""

    def start_episode(self, seed: int | None = None) -> Observation:
        self.battery = 30.0
        return self._with_battery(super().start_episode(seed))

    def observe(self) -> Observation:
        self.battery -= 4.0
        return self._with_battery(super().observe())

    def _with_battery(self, obs: Observation) -> Observation:
        obs.extras[BATTERY_KEY] = self.battery
        return obs


class ScriptedPilot(Pilot):
    """Flies one constant action; optionally sends this process SIGINT (a person's Ctrl-C) at a step."""

    name = "scripted"

    def __init__(self, action: np.ndarray, interrupt_at: int | None = None) -> None:
        self.action, self.interrupt_at, self.steps = action, interrupt_at, 0

    def act(self, obs: Observation) -> np.ndarray:
        self.steps += 1
        if self.steps == self.interrupt_at:
            os.kill(os.getpid(), signal.SIGINT)
        return self.action


def test_default_fence_is_the_room_less_a_margin_and_bad_configs_are_refused() -> None:
    config = SafetyConfig()
    assert (config.fence_min, config.fence_max) == room_fence(RoomSpec(), 0.3) == ((0.3, -1.2, 0.3), (4.7, 1.2, 2.2))
    assert config.watchdog_s == 0.5 and config.battery_floor_pct == 20.0
    for bad in (dict(fence_min=(5.0, 0.0, 0.0)), dict(watchdog_s=0.0), dict(max_action=(1.5, 1, 1, 1)),
                dict(battery_floor_pct=120.0), dict(max_command_rate_hz=-1.0)):
        with pytest.raises(BadArgumentError):
            SafetyConfig(**bad)
    facts = guarded(_sim()).describe()
    assert facts["vehicle"] == "sim-quadroom" and facts["safety"]["fence_max"] == (4.7, 1.2, 2.2)


def test_geofence_hovers_lands_and_refuses_motion_until_the_next_episode() -> None:
    sim = _sim()
    guard = guarded(sim)
    guard.start_episode(seed=0)
    for _ in range(40):
        guard.command(BACKWARD)
        obs = guard.observe()
        if "geofence" in _events(obs):
            break
    else:
        pytest.fail("the quad never left the geofence")
    event = obs.extras[SAFETY_EVENTS_KEY][0]
    assert event["detail"]["position"][0] < 0.3 and event["detail"]["response"] == "land"
    assert event["time_ns"] == obs.timestamp_ns and not obs.collided
    assert guard.landed_by == "geofence" and guard.grounded_by is None
    speeds = []
    for _ in range(5):
        guard.command(BACKWARD)  # refused
        obs = guard.observe()
        assert np.array_equal(sim.dynamics.command, np.zeros(4)) and not _events(obs)
        speeds.append(np.linalg.norm(obs.state[:3]))
    assert speeds[-1] < 0.2 < speeds[0]  # braking to a hover
    guard.start_episode(seed=1)  # a new episode flies again
    guard.command(FORWARD)
    guard.observe()
    assert guard.landed_by is None and np.array_equal(sim.dynamics.command, FORWARD)


def test_watchdog_hovers_once_per_lapse_on_the_simulators_clock() -> None:
    sim = _sim()
    guard = guarded(sim, SafetyConfig(max_command_rate_hz=sim.control_rate_hz))
    guard.start_episode(seed=0)
    for _ in range(10):  # a pilot that commands every tick (at exactly the rate limit) trips nothing
        guard.command(TURN)
        assert not _events(guard.observe())
    fired = [_events(guard.observe()) for _ in range(8)]  # then the commands stop
    assert sum(e == ["watchdog"] for e in fired) == 1 and fired[2] == ["watchdog"]  # 0.6 s > 0.5 s idle
    assert np.array_equal(sim.dynamics.command, np.zeros(4))
    guard.command(TURN)
    guard.observe()
    assert np.array_equal(sim.dynamics.command, TURN)  # a fresh command flies again, the next lapse fires again
    assert sum(_events(guard.observe()) == ["watchdog"] for _ in range(6)) == 1


def test_watchdog_and_rate_limit_on_an_injected_clock() -> None:
    now = [0.0]
    sim = _sim()
    guard = SafetyGuard(sim, SafetyConfig(max_command_rate_hz=5.0), clock=lambda: now[0])
    guard.start_episode(seed=0)
    first, second = np.array([0.2, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.3, 0.0])
    guard.command(first)
    now[0] = 0.05
    guard.command(second)  # too soon after the first: held
    now[0] = 0.1
    obs = guard.observe()
    assert _events(obs) == ["rate_limit"] and np.array_equal(sim.dynamics.command, first)
    now[0] = 0.3
    assert not _events(guard.observe())  # 0.25 s idle; the held command goes out now
    assert np.array_equal(sim.dynamics.command, second)
    now[0] = 0.6
    obs = guard.observe()
    assert _events(obs) == ["watchdog"] and np.array_equal(sim.dynamics.command, np.zeros(4))
    assert obs.extras[SAFETY_EVENTS_KEY][0]["detail"]["idle_s"] == pytest.approx(0.55)
    now[0] = 0.9
    assert not _events(guard.observe())


def test_battery_floor_lands_and_grounds() -> None:
    sim = LowBatteryQuad(SimConfig(camera=CameraSpec(32, 24), camera_fps=5.0))
    guard = guarded(sim)
    assert not _events(guard.start_episode(seed=0))
    fired = []
    for _ in range(4):
        guard.command(FORWARD)
        fired.append(guard.observe())
    assert [_events(o) for o in fired] == [[], [], ["battery"], []]  # 22 %, 18 % < 20 %
    assert fired[2].extras[SAFETY_EVENTS_KEY][0]["detail"]["battery_pct"] == 18.0
    assert guard.landed_by == guard.grounded_by == "battery"
    assert np.array_equal(sim.dynamics.command, np.zeros(4))
    with pytest.raises(VehicleError, match="grounded"):
        guard.start_episode()


def test_emergency_key_lands_through_the_guard() -> None:
    sim = _sim()
    guard = guarded(sim)
    read, write = os.pipe()
    pilot = KeyboardPilot(fd=read, on_emergency=guard.emergency_land)
    try:
        obs = guard.start_episode(seed=0)
        os.write(write, b"w")
        guard.command(pilot.act(obs))
        obs = guard.observe()
        assert np.array_equal(sim.dynamics.command, [0, 0.5, 0, 0])
        os.write(write, b"l")
        assert np.array_equal(pilot.act(obs), np.zeros(4))
        guard.command(FORWARD)
        obs = guard.observe()
    finally:
        pilot.close()
        os.close(read)
        os.close(write)
    assert _events(obs) == ["emergency_land"] and obs.extras[SAFETY_EVENTS_KEY][0]["detail"]["reason"] == "operator"
    assert guard.grounded_by == "emergency_land" and np.array_equal(sim.dynamics.command, np.zeros(4))


def test_limits_clamp_axes_and_stop_speeding_up() -> None:
    sim = _sim()
    guard = guarded(sim, SafetyConfig(max_action=(0.3, 1.0, 0.3, 0.3), max_speed_mps=0.5))
    guard.start_episode(seed=0)
    guard.command([1.0, 0.0, -0.2, -1.0])
    assert _events(guard.observe()) == ["action_limit"]
    assert np.array_equal(sim.dynamics.command, [0.3, 0.0, -0.2, -0.3])
    guard.command([0.0, 1.0, 0.0, 0.5])  # still clamped: no second event
    assert not _events(guard.observe()) and np.array_equal(sim.dynamics.command, [0.0, 1.0, 0.0, 0.3])
    while np.linalg.norm(guard.observe().state[:3]) <= 0.5:  # full forward (1.5 m/s) until over 0.5 m/s
        guard.command([0.0, 1.0, 0.0, 0.0])
    guard.command([0.0, 1.0, 0.0, 0.0])
    assert _events(guard.observe()) == ["speed_limit"]
    assert np.array_equal(sim.dynamics.command, np.zeros(4))  # forward zeroed while too fast
    guard.command([0.0, -1.0, 0.0, 0.0])  # braking is allowed
    guard.observe()
    assert sim.dynamics.command[1] == -1.0


def test_recorder_logs_safety_events_and_ends_guarded_episodes(tmp_path: Path) -> None:
    path = tmp_path / "fenced.mcap"
    guard = guarded(_sim())
    summary = record(guard, ScriptedPilot(BACKWARD), path, RecordBudget(episodes=2, max_steps=40), seed=0,
                     progress=False)
    assert summary.outcomes == {"safety": 2} and not summary.interrupted
    reader = FlightLogReader(path)
    events = [m for m in reader.messages([TOPIC_SAFETY_EVENTS])]
    assert [m.json()["event"] for m in events] == ["geofence", "geofence"]
    assert {m.schema_name for m in events} == {"mghdata.SafetyEvent"}
    assert [m.json()["episode"] for m in events] == [0, 1]
    ends = [m.json() for m in reader.messages([TOPIC_EPISODE]) if m.json()["event"] == "end"]
    assert [e["outcome"] for e in ends] == ["safety", "safety"] and ends[0]["steps"] == events[0].json()["step"]
    assert all("extras" not in m.json() for m in reader.messages([TOPIC_STATE]))  # events live on their topic
    assert reader.recording()["safety"]["watchdog_s"] == 0.5
    assert validate(path) == []


def test_ctrl_c_lands_before_the_file_is_closed(tmp_path: Path) -> None:
    path = tmp_path / "stopped.mcap"
    guard = guarded(_sim())
    summary = record(guard, ScriptedPilot(np.zeros(4), interrupt_at=3), path, RecordBudget(episodes=5), seed=0,
                     progress=False)
    assert summary.interrupted and summary.outcomes == {"interrupted": 1}
    events = [m.json() for m in FlightLogReader(path).messages([TOPIC_SAFETY_EVENTS])]
    assert events == [{"episode": 0, "event": "emergency_land", "detail": {"reason": "interrupted",
                                                                             "response": "land"}}]
    assert guard.grounded_by == "emergency_land"


def test_keyboard_emergency_ends_the_recording(tmp_path: Path) -> None:
    path = tmp_path / "emergency.mcap"
    guard = guarded(_sim())
    read, write = os.pipe()
    os.write(write, b"wl")
    try:
        summary = record(guard, KeyboardPilot(fd=read, on_emergency=guard.emergency_land), path,
                         RecordBudget(episodes=5), seed=0, progress=False)
    finally:
        os.close(read)
        os.close(write)
    assert summary.outcomes == {"safety": 1} and summary.samples == 1
    assert [m.json()["event"] for m in FlightLogReader(path).messages([TOPIC_SAFETY_EVENTS])] == ["emergency_land"]
