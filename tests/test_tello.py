"""The Tello client against the Tello emulator on loopback: real UDP sockets, free ephemeral ports."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np
import pytest

from mghdata.errors import LinkLostError, VehicleError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_VIDEO
from mghdata.quadroom.pilots import RandomPilot
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.base import VIDEO_KEY
from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig
from mghdata.vehicles.guard import guarded
from mghdata.vehicles.tello import TelloConfig, TelloVehicle, has_keyframe, parse_state


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(autouse=True)
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    leaked = [t.name for t in set(threading.enumerate()) - before if t.name.startswith("tello")]
    assert not leaked, f"threads left running: {leaked}"


@pytest.fixture
def fly() -> Iterator[Callable[..., tuple[TelloEmulator, TelloVehicle]]]:
    """``fly(video=..., **emulator_fields)``: a started emulator and a vehicle connected to it; both closed after."""
    opened: list = []

    def make(video: bool = False, vehicle: dict | None = None, **emulator: object) -> tuple[TelloEmulator,
                                                                                          TelloVehicle]:
        state_port, video_port = _free_port(), _free_port()
        emu_config = TelloEmulatorConfig(command_port=0, state_port=state_port, video_port=video_port,
                                         camera_size=(160, 120), seed=0)
        emu = TelloEmulator(replace(emu_config, **emulator)).start()
        opened.append(emu)
        config = TelloConfig(host="127.0.0.1", command_port=emu.command_port, state_port=state_port,
                             video_port=video_port, local_host="127.0.0.1", video=video, maneuver_timeout_s=10)
        tello = TelloVehicle(replace(config, **(vehicle or {})))
        opened.append(tello)
        return emu, tello

    yield make
    for thing in reversed(opened):
        (thing.close if isinstance(thing, TelloVehicle) else thing.stop)()


def test_handshake_and_reads(fly: Callable) -> None:
    emu, tello = fly()
    assert tello.sdk == "ok"
    assert tello.query("battery") == "100"
    assert tello.query("sdk") == "20"
    assert emu.commands_received == 3


def test_session_state_follows_commands(fly: Callable) -> None:
    emu, tello = fly()
    obs = tello.start_episode()
    assert emu.flying and tello.flying
    assert obs.extras["height_m"] > 0.5 and obs.extras["battery_pct"] > 90
    start = emu.sim.dynamics.position.copy()
    states: dict[str, list[np.ndarray]] = {}
    for name, action in (("forward", [0, 0.6, 0, 0]), ("right", [0.6, 0, 0, 0]), ("up", [0, 0, 0.5, 0])):
        for _ in range(5):  # 1 s each at 5 Hz
            tello.command(np.array(action))
            states.setdefault(name, []).append(tello.observe().state)
    forward, right, up = (np.mean(states[k][-2:], axis=0) for k in ("forward", "right", "up"))
    assert forward[0] > 0.5 and abs(forward[1]) < 0.2   # FLU: pitch forward is +x
    assert right[1] < -0.5 and abs(right[0]) < 0.2      # roll right is -y
    assert up[2] > 0.3                                  # throttle up is +z
    moved = emu.sim.dynamics.position - start
    assert moved[0] > 0.5 and moved[1] < -0.5 and moved[2] > 0.2
    tello.land()
    assert not emu.flying and not tello.flying


def test_malformed_state_packets_are_counted_and_skipped(fly: Callable) -> None:
    _, tello = fly()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for junk in (b"garbage", b"\xff\xfe\x00", b"pitch:x;roll:1;", b"pitch:1;roll:nan;" * 3):
            sock.sendto(junk, ("127.0.0.1", tello.config.state_port))
    time.sleep(0.3)
    obs = tello.observe()
    assert obs.extras["malformed_state_packets"] == 4
    assert obs.extras["battery_pct"] == 100 and np.all(np.isfinite(obs.state))


def test_state_parser_takes_a_robomaster_tt_packet() -> None:
    text = ("mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:1;roll:-2;yaw:3;vgx:0;vgy:0;vgz:0;templ:60;temph:62;tof:10;h:0;"
            "bat:87;baro:99.50;time:0;agx:1.00;agy:-2.00;agz:-999.00;\r\n")
    assert parse_state(text)["bat"] == 87


def test_unreachable_drone_is_a_vehicle_error() -> None:
    port = _free_port()
    config = TelloConfig(host="127.0.0.1", command_port=port, state_port=_free_port(), local_host="127.0.0.1",
                         video=False, command_timeout_s=0.2, retries=2)
    with pytest.raises(VehicleError, match=f"127.0.0.1:{port} did not answer 'command'"):
        TelloVehicle(config)


def test_keepalive_holds_off_the_auto_land(fly: Callable) -> None:
    emu, tello = fly(vehicle={"keepalive_s": 0.3}, auto_land_s=1.0)
    tello.start_episode()
    time.sleep(1.8)
    assert emu.flying  # hovering on the keep-alive
    tello.command(np.zeros(4))


def test_auto_land_without_commands(fly: Callable) -> None:
    emu, tello = fly(vehicle={"keepalive_s": 30.0}, auto_land_s=0.5)
    tello.start_episode()
    deadline = time.monotonic() + 5
    while emu.flying and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not emu.flying


def test_video_frames_decode_at_the_stream_rate(fly: Callable) -> None:
    _, tello = fly(video=True, video_fps=30.0)
    time.sleep(0.5)
    tello.observe()  # drop the frames of the start
    frames, units = [], []
    for _ in range(10):  # 2 s
        obs = tello.observe()
        frames += obs.frames
        units += obs.extras[VIDEO_KEY]
    assert 40 <= len(frames) <= 66
    assert frames[-1].image.shape == (120, 160, 3) and frames[-1].image.dtype == np.uint8
    assert any(has_keyframe(au) for _, au in units)  # one a second
    assert obs.extras["video_decode_errors"] == 0


def test_a_late_tick_is_not_made_up_by_a_short_one(fly: Callable) -> None:
    _, tello = fly()
    tello.observe()
    time.sleep(0.3)  # the caller's work overran its tick
    late = time.monotonic()
    tello.observe()  # at once
    tello.observe()
    assert time.monotonic() - late > 0.18  # a whole period after it, not the rest of the missed one


def _until(condition: Callable[[], bool], tello: TelloVehicle, limit_s: float) -> None:
    """Fly control ticks (hovering) until ``condition()``; fail after ``limit_s``."""
    deadline = time.monotonic() + limit_s
    while not condition():
        assert time.monotonic() < deadline, "waited too long"
        tello.command(np.zeros(4))
        tello.observe()


def test_a_video_stall_does_not_hold_up_control(fly: Callable) -> None:
    emu, tello = fly(video=True, video_stall_after_s=3.0, video_stall_for_s=2.5)
    assert len(tello.start_episode().frames) == 1  # streaming; the newest frame only, not the take-off's
    _until(lambda: emu.video_stalled, tello, 5)
    tello.observe()  # frames still on their way when it began
    speeds = []
    for _ in range(8):  # 1.6 s forward with no video
        tello.command(np.array([0, 0.6, 0, 0]))
        obs = tello.observe()
        assert not obs.frames and not obs.extras[VIDEO_KEY]
        speeds.append(obs.state[0])
    # All eight ticks came and went inside the 2.5 s stall: control did not wait for the video.
    assert emu.video_stalled and emu.video_units_withheld > 30
    assert speeds[-1] > 0.5 and speeds[-1] > speeds[0] + 0.3  # fresh state: it follows the command
    _until(lambda: not emu.video_stalled, tello, 3)
    frames, deadline = [], time.monotonic() + 2.5
    while len(frames) < 10 and time.monotonic() < deadline:  # decodable again from a keyframe on at the latest
        frames += tello.observe().frames
    assert len(frames) >= 10


def test_a_session_survives_loss_and_latency(fly: Callable) -> None:
    """20 % of datagrams lost either way and 50 ms of latency: retries and the state carry the session.

    The losses are seeded per stream: with seed 26 a reply to ``battery?``, the take-off's ``ok``
    (the state shows it done) and the first ``land`` (the state shows no descent: sent again) are lost.
    """
    emu, tello = fly(loss=0.2, latency_s=0.05, seed=26, vehicle={"retries": 8, "maneuver_resend_s": 1.0})
    assert tello.query("battery") == "100"
    obs = tello.start_episode()
    assert emu.flying and obs.extras["height_m"] > 0.5
    start = emu.sim.dynamics.position.copy()
    speeds = []
    for _ in range(10):  # 2 s forward
        tello.command(np.array([0, 0.6, 0, 0]))
        speeds.append(tello.observe().state[0])  # it raises where no state came for 1 s
    assert np.mean(speeds[-3:]) > 0.5
    assert emu.sim.dynamics.position[0] - start[0] > 0.5
    tello.land()
    assert not emu.flying and not tello.flying
    assert emu.datagrams_lost >= 10  # the fault did act


def test_link_drop_raises_and_leaves_a_valid_log(fly: Callable, tmp_path) -> None:
    emu, tello = fly(video=True, drop_after_s=2.5)
    path = tmp_path / "tello.mcap"
    with pytest.raises(LinkLostError, match="lost the link"):  # ended by the drop, not the 30 s budget
        record(guarded(tello), RandomPilot(), path, RecordBudget(duration=30), seed=1, source="tello",
               progress=False)
    messages = list(FlightLogReader(path).messages())
    topics = Counter(m.topic for m in messages)
    assert topics[TOPIC_VIDEO] > 10 and topics["/vehicle/state"] > 3 and topics["/camera/image"] > 10
    events = [m.json() for m in messages if m.topic == "/safety/events"]
    assert events[-1]["event"] == "link_lost" and "lost the link" in events[-1]["detail"]["error"]
    assert [m.json() for m in messages if m.topic == "/episode"][-1]["outcome"] == "link_lost"


def test_a_trained_mgh_policy_flies_the_emulated_tello_and_is_logged(fly: Callable, quad_dataset, tmp_path) -> None:
    """Issue 5's policies as pilots: a `train ddpg` checkpoint flies the Tello through the recorder."""
    from train.goal_policy import GoalPolicy, PolicyPilot
    from train.mgh import MghConfig
    from train.mgh import train as train_ddpg

    run = train_ddpg(MghConfig(dataset=str(quad_dataset), output=str(tmp_path / "her"), variant="ddpg-her",
                               real_samples=30, pretrain_updates=10, updates_per_episode=5, encoder_epochs=1,
                               eval_every=1000, eval_episodes=1, max_steps=15, batch_size=16, hidden=(16, 16),
                               threads=1), progress=False)
    _, tello = fly(video=True)
    path = tmp_path / "policy-tello.mcap"
    summary = record(guarded(tello), PolicyPilot(GoalPolicy.load(run)), path, RecordBudget(samples=8, max_steps=8),
                     seed=1, source="tello", progress=False)
    assert summary.samples == 8
    reader = FlightLogReader(path)
    topics = Counter(m.topic for m in reader.messages())
    assert topics["/pilot/action"] == 8 and topics[TOPIC_VIDEO] > 10
    assert reader.recording()["pilot"] == "policy"
