"""The parsers of what comes from outside, fuzzed with hypothesis: Tello state and command strings, MAVLink frames
fed to the vehicle, tlog import of damaged real logs, config and scenario YAML. Each input must end in the project's
error (one line) or a valid result, never another exception, and a reader thread must outlive whatever it reads.

The default run is small and deterministic (``derandomize``); ``-m slow`` runs each fuzzer far longer. Inputs that
once broke a parser are kept as plain regression tests below the fuzzers.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import socket
import struct
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from conftest import shared_data
from mghdata.errors import BadArgumentError, MghdataError, VehicleError
from mghdata.vehicles.tello import STATE_FIELDS, STATE_LIMIT, parse_state, state_from_tello

SMALL, LONG = 40, 1000
"""Examples per fuzzer: in the default suite, and with ``-m slow``."""


def fuzz(strategy: st.SearchStrategy, check: Callable[[Any], None], examples: int) -> None:
    """Run ``check`` on ``examples`` inputs drawn from ``strategy``: deterministic, no example database."""
    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(strategy)
    def run(case: Any) -> None:
        check(case)

    run()


def one_line(error: BaseException) -> None:
    message = str(error)
    assert message and "\n" not in message and "Traceback" not in message, message


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# --- Tello: the state string ---------------------------------------------------------------------------------

GOOD_STATE = dict(zip(STATE_FIELDS, ("1", "-2", "30", "0", "0", "0", "60", "63", "10", "0", "87", "100.12", "0",
                                      "1.00", "-2.00", "-999.00")))
numbers_as_text = st.one_of(st.floats().map(repr), st.integers(-10**400, 10**400).map(str),
                            st.text("0123456789.e+-_naif", max_size=12), st.text(max_size=6))


@st.composite
def state_packets(draw: st.DrawFn) -> bytes:
    """A Tello state datagram: a good one with some values, names and separators changed, or noise."""
    fields = dict(GOOD_STATE)
    for name in draw(st.lists(st.sampled_from(STATE_FIELDS), max_size=5)):
        fields[name] = draw(numbers_as_text)
    for name in draw(st.lists(st.sampled_from(STATE_FIELDS), max_size=2)):
        fields.pop(name, None)
    if draw(st.booleans()):
        fields[draw(st.text(max_size=5))] = draw(numbers_as_text)  # a RoboMaster TT's extra, or junk
    text = ";".join(f"{k}:{v}" for k, v in fields.items()) + draw(st.sampled_from([";\r\n", ";", "", ";;:"]))
    packet = text.encode("utf-8", "surrogatepass")
    return draw(st.one_of(st.just(packet), st.binary(max_size=300),
                          st.builds(lambda cut: packet[:cut], st.integers(0, len(packet)))))


def _state_case(packet: bytes) -> None:
    """As the vehicle's listener reads it: ASCII, then the parser; a packet is a whole plausible one or refused."""
    try:
        fields = parse_state(packet.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        return
    assert set(fields) == set(STATE_FIELDS) and all(abs(v) < STATE_LIMIT for v in fields.values())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow to float32 infinity warns
        state, attitude = state_from_tello(fields)
    assert np.all(np.isfinite(state)) and np.all(np.isfinite(attitude))


def test_tello_state_strings_parse_or_are_refused() -> None:
    fuzz(state_packets(), _state_case, SMALL)


@pytest.mark.slow
def test_tello_state_strings_parse_or_are_refused_long() -> None:
    fuzz(state_packets(), _state_case, LONG * 5)


# --- Tello: commands and their replies, over real sockets ------------------------------------------------------

SDK_WORDS = ["command", "rc", "takeoff", "land", "emergency", "streamon", "streamoff", "speed", "battery?", "sdk?",
             "time?", "wifi?", "sn?", "speed?", "flip", "go", "up", "cw"]
commands = st.one_of(
    st.builds(lambda word, args: " ".join([word, *args]), st.sampled_from(SDK_WORDS),
              st.lists(st.one_of(st.integers(-10**400, 10**400).map(str), numbers_as_text), max_size=5)),
    st.text(max_size=40),
    st.binary(max_size=80).map(lambda b: b.decode("latin-1")),
)


@pytest.fixture
def tello_emulator() -> Iterator[tuple[Any, socket.socket]]:
    """A Tello emulator on free ports and a client socket that has put it in SDK mode."""
    from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig

    config = TelloEmulatorConfig(command_port=0, state_port=free_udp_port(), video_port=free_udp_port(),
                                 camera_size=(64, 48), seed=0, auto_land_s=1.0)
    with TelloEmulator(config) as emulator, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", config.state_port))  # the state comes here; replies to commands too
        client.settimeout(2.0)
        yield emulator, client


def _answers(client: socket.socket, emulator: Any, command: bytes, expected: bytes) -> bool:
    """Send ``command`` and read replies (late ones of earlier commands, and state) until ``expected``."""
    client.sendto(command, ("127.0.0.1", emulator.command_port))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            if client.recv(4096).strip() == expected:
                return True
        except TimeoutError:
            return False
    return False


def _emulator_case(emulator: Any, client: socket.socket) -> Callable[[str], None]:
    def case(text: str) -> None:
        client.sendto(text.encode("utf-8", "surrogatepass")[:2048], ("127.0.0.1", emulator.command_port))
        assert all(t.is_alive() for t in emulator._threads), f"the emulator died on {text!r}"
    return case


def test_the_tello_emulator_survives_any_command(tello_emulator: tuple) -> None:
    emulator, client = tello_emulator
    assert _answers(client, emulator, b"command", b"ok")
    fuzz(commands, _emulator_case(emulator, client), SMALL)
    assert _answers(client, emulator, b"sdk?", b"20")  # and it still answers


@pytest.mark.slow
def test_the_tello_emulator_survives_any_command_long(tello_emulator: tuple) -> None:
    emulator, client = tello_emulator
    assert _answers(client, emulator, b"command", b"ok")
    fuzz(commands, _emulator_case(emulator, client), LONG)
    assert _answers(client, emulator, b"sdk?", b"20")


def _connect_to_a_drone_that_answers(reply: bytes) -> None:
    """A ``TelloVehicle`` whose drone answers ``command`` with ``reply``: it connects (an ``ok``) or refuses in
    one line (a :class:`VehicleError`)."""
    from mghdata.vehicles.tello import TelloConfig, TelloVehicle

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as drone:
        drone.bind(("127.0.0.1", 0))
        drone.settimeout(3.0)

        def answer() -> None:
            try:
                _, sender = drone.recvfrom(2048)
                drone.sendto(reply, sender)
            except (TimeoutError, OSError):
                pass

        responder = threading.Thread(target=answer, daemon=True)
        responder.start()
        config = TelloConfig(host="127.0.0.1", command_port=drone.getsockname()[1], state_port=free_udp_port(),
                             local_host="127.0.0.1", video=False, retries=1, command_timeout_s=1.0)
        try:
            TelloVehicle(config).close()
            assert reply.decode("utf-8", "replace").strip().lower() == "ok", reply
        except VehicleError as exc:
            one_line(exc)
        responder.join()


replies = st.one_of(st.binary(max_size=64), st.sampled_from([b"ok", b"OK\r\n", b" ok ", b"error", b"\xff\xfe",
                                                             b"ok\x00", b"unknown command: command"]))


def test_the_tello_client_takes_any_reply_to_its_handshake() -> None:
    fuzz(replies, _connect_to_a_drone_that_answers, 15)


@pytest.fixture
def tello_flight() -> Iterator[tuple[Any, Any]]:
    """A started Tello emulator and a vehicle connected to it (no video), on free ports."""
    from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig
    from mghdata.vehicles.tello import TelloConfig, TelloVehicle

    state_port = free_udp_port()
    with TelloEmulator(TelloEmulatorConfig(command_port=0, state_port=state_port, video_port=free_udp_port(),
                                           camera_size=(64, 48), seed=0)) as emulator:
        vehicle = TelloVehicle(TelloConfig(host="127.0.0.1", command_port=emulator.command_port,
                                           state_port=state_port, local_host="127.0.0.1", video=False))
        try:
            yield emulator, vehicle
        finally:
            vehicle.close()


def test_the_tello_state_listener_outlives_any_datagram(tello_flight: tuple) -> None:
    _, vehicle = tello_flight
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        def case(packet: bytes) -> None:
            sender.sendto(packet or b"\x00", ("127.0.0.1", vehicle.config.state_port))
        fuzz(state_packets(), case, SMALL)
    time.sleep(0.3)  # the listener reads what was sent, and the emulator's next packets
    assert all(t.is_alive() for t in vehicle._threads)
    obs = vehicle.observe()
    assert np.all(np.isfinite(obs.state)) and obs.extras["malformed_state_packets"] >= 0


# --- MAVLink: frames fed to the vehicle's parser ---------------------------------------------------------------

u8, u16, u32 = st.integers(0, 255), st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1)
i8, i16, i32 = st.integers(-128, 127), st.integers(-2**15, 2**15 - 1), st.integers(-2**31, 2**31 - 1)
f32 = st.floats(width=32)
messages = st.one_of(
    st.builds(mavlink.MAVLink_heartbeat_message, u8, u8, u8, u32, u8, st.just(3)),
    st.builds(mavlink.MAVLink_attitude_message, u32, f32, f32, f32, f32, f32, f32),
    st.builds(mavlink.MAVLink_local_position_ned_message, u32, f32, f32, f32, f32, f32, f32),
    st.builds(mavlink.MAVLink_statustext_message, u8, st.binary(max_size=50)),
    st.builds(mavlink.MAVLink_command_ack_message, u16, u8),
    st.builds(mavlink.MAVLink_sys_status_message, u32, u32, u32, u16, u16, i16, i8, u16, u16, u16, u16, u16, u16),
    st.builds(mavlink.MAVLink_battery_status_message, u8, u8, u8, i16, st.lists(u16, min_size=10, max_size=10),
              i16, i32, i32, i8),
    st.builds(mavlink.MAVLink_extended_sys_state_message, u8, u8),
    st.builds(mavlink.MAVLink_param_value_message, st.binary(max_size=16), f32, u8, u16, u16),
    st.builds(mavlink.MAVLink_global_position_int_message, u32, i32, i32, i32, i32, i16, i16, i16, u16),
)


@st.composite
def mavlink_streams(draw: st.DrawFn) -> bytes:
    """Valid MAVLink 1 and 2 frames of hostile values from any system, then damaged: bytes flipped, cut, noise."""
    out = bytearray()
    for message in draw(st.lists(messages, max_size=6)):
        mav = mavlink.MAVLink(None, draw(st.sampled_from([1, 255, 0, 42])), draw(u8))
        mav.WIRE_PROTOCOL_VERSION = draw(st.sampled_from(["1.0", "2.0"]))
        out += message.pack(mav)
    for position, value in draw(st.lists(st.tuples(st.integers(0, 10**6), u8), max_size=6)):
        if out:
            out[position % len(out)] = value
    cut = draw(st.integers(0, len(out)))
    noise = draw(st.binary(max_size=64))
    return draw(st.sampled_from([bytes(out), bytes(out[:cut]) + noise + bytes(out[cut:]), noise + bytes(out)]))


def _parse_like_the_vehicle(stream: bytes) -> None:
    """Read ``stream`` through a pymavlink connection's ``recv_msg`` (framing, CRC, ``post_message``) as the
    vehicle's reader does: messages, or BAD_DATA, never an exception."""
    os.environ["MAVLINK20"] = "1"  # as the vehicle sets it: pymavlink picks the dialect's version by it
    with tempfile.NamedTemporaryFile(suffix=".raw") as raw:  # .raw: pymavlink's reader of a plain byte stream
        raw.write(stream)
        raw.flush()
        conn = mavutil.mavlink_connection(raw.name, dialect="ardupilotmega", notimestamps=True)
        try:
            for _ in range(len(stream) + 1):
                msg = conn.recv_msg()
                if msg is None:
                    break
                assert isinstance(msg, mavlink.MAVLink_message)
                msg.to_dict()
                if msg.get_type() == "HEARTBEAT":
                    conn.probably_vehicle_heartbeat(msg)
        finally:
            conn.close()


def test_mavlink_streams_parse_into_messages_or_bad_data() -> None:
    fuzz(mavlink_streams(), _parse_like_the_vehicle, SMALL * 2)


@pytest.mark.slow
def test_mavlink_streams_parse_into_messages_or_bad_data_long() -> None:
    fuzz(st.one_of(mavlink_streams(), st.binary(max_size=2000)), _parse_like_the_vehicle, LONG * 3)


@pytest.fixture
def mavlink_flight() -> Iterator[tuple[Any, Any]]:
    """A MAVLink emulator and a vehicle connected to it over a real loopback TCP socket."""
    from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig
    from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle

    with MavlinkEmulator(MavlinkEmulatorConfig(port=0, seed=0)) as emulator:
        vehicle = MavlinkVehicle(MavlinkConfig(url=emulator.url, connect_timeout_s=5))
        try:
            yield emulator, vehicle
        finally:
            vehicle.close()


def _inject_into(emulator: Any, vehicle: Any) -> Callable[[bytes], None]:
    def case(stream: bytes) -> None:
        emulator.inject(stream)
        assert vehicle._reader.is_alive(), f"the MAVLink reader died on {stream!r}"
    return case


def _still_flying(vehicle: Any) -> None:
    time.sleep(0.5)  # the reader has read it all, and the emulator's own telemetry since
    assert vehicle._reader.is_alive()
    try:
        vehicle.observe()
    except VehicleError as exc:  # e.g. a spoofed HEARTBEAT's system took over the link: a clean refusal
        one_line(exc)


def test_the_mavlink_vehicle_reader_outlives_any_bytes_on_its_socket(mavlink_flight: tuple) -> None:
    emulator, vehicle = mavlink_flight
    fuzz(mavlink_streams(), _inject_into(emulator, vehicle), SMALL)
    emulator.inject(b"\x00garbage\x17" * 3)  # at least some bad data, whatever the examples were
    _still_flying(vehicle)
    assert vehicle.bad_data > 0


@pytest.mark.slow
def test_the_mavlink_vehicle_reader_outlives_any_bytes_on_its_socket_long(mavlink_flight: tuple) -> None:
    emulator, vehicle = mavlink_flight
    fuzz(st.one_of(mavlink_streams(), st.binary(max_size=1000)), _inject_into(emulator, vehicle), LONG)
    _still_flying(vehicle)


def test_the_mavlink_vehicle_drops_telemetry_that_is_not_numbers(mavlink_flight: tuple) -> None:
    emulator, vehicle = mavlink_flight
    mav = mavlink.MAVLink(None, 1, 1)  # the emulated autopilot's own system and component
    for _ in range(50):
        emulator.inject(mavlink.MAVLink_attitude_message(0, float("nan"), float("inf"), 0, 0, 0, 0).pack(mav))
        emulator.inject(mavlink.MAVLink_local_position_ned_message(0, float("nan"), 0, 0, 0, 0, 0).pack(mav))
        time.sleep(0.01)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            obs = vehicle._observation(peek=True)
        assert np.all(np.isfinite(obs.state)) and np.all(np.isfinite(obs.attitude))
        assert np.all(np.isfinite(obs.position))


# --- tlog import: damaged real logs ---------------------------------------------------------------------------

def _tlogs() -> list[bytes]:
    small = shared_data("mavlink", "dronekit_log_upload_test.tlog").read_bytes()
    flight = shared_data("mavlink", "dronekit_flight.tlog").read_bytes()[:60_000]  # its first few hundred records
    return [small, flight]


@st.composite
def tlog_bytes(draw: st.DrawFn, logs: list[bytes]) -> bytes:
    """A real tlog cut at both ends, bytes flipped, noise put in; or records made of hostile messages."""
    data = bytearray(logs[draw(st.integers(0, len(logs) - 1))])  # by index: hypothesis would repr 60 kB
    for position, value in draw(st.lists(st.tuples(st.integers(0, 10**7), u8), max_size=20)):
        data[position % len(data)] = value
    start, stop = draw(st.integers(0, len(data))), draw(st.integers(0, len(data)))
    noise = draw(st.binary(max_size=32))
    made = bytearray()
    for message, stamp in draw(st.lists(st.tuples(messages, st.integers(0, 2**64 - 1)), max_size=8)):
        mav = mavlink.MAVLink(None, draw(u8), draw(u8))
        mav.WIRE_PROTOCOL_VERSION = draw(st.sampled_from(["1.0", "2.0"]))
        made += struct.pack(">Q", stamp) + message.pack(mav)
    return noise + bytes(data[min(start, stop):max(start, stop)]) + bytes(made)


def _import_case(data: bytes) -> None:
    from mghdata.log.reader import FlightLogReader
    from mghdata.log.tlog import import_tlog

    with tempfile.TemporaryDirectory() as folder:
        log, out = Path(folder) / "in.tlog", Path(folder) / "out.mcap"
        log.write_bytes(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)  # a NaN pose's quaternion warns
                result = import_tlog(log, out)
        except MghdataError as exc:
            one_line(exc)
            assert not out.exists()
            return
        assert result.messages > 0 and log.read_bytes() == data
        reader = FlightLogReader(out)
        reader.recording()
        assert sum(1 for _ in reader.messages()) >= result.messages


def test_tlog_import_of_damaged_real_logs() -> None:
    fuzz(tlog_bytes(_tlogs()), _import_case, SMALL)


@pytest.mark.slow
def test_tlog_import_of_damaged_real_logs_long() -> None:
    fuzz(tlog_bytes(_tlogs()), _import_case, LONG)


# --- config YAML ---------------------------------------------------------------------------------------------

yaml_leaves = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(), st.text(max_size=8),
                        st.sampled_from(["auto", "cpu", "cuda", "hybrid", "four-worker", "mgh", "future", "linear",
                                         "ray", "a2g-3v2", "CartPole-v1", "gan", "mse", "bf16", "local"]))
yaml_values = st.recursive(yaml_leaves, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                st.dictionaries(st.text(max_size=5), inner,
                                                                                max_size=3)), max_leaves=6)


def _stages() -> dict[type, dict]:
    from train.bc import BCConfig
    from train.discrete import RLConfig
    from train.gan import GanConfig
    from train.mgh import MghConfig
    from train.ppo import PPOConfig

    return {BCConfig: {"dataset": "d", "output": "o"}, RLConfig: {"algo": "a2c", "output": "o"},
            GanConfig: {"dataset": "d", "output": "o"}, MghConfig: {"dataset": "d", "output": "o"},
            PPOConfig: {"output": "o"}}


@st.composite
def config_files(draw: st.DrawFn, stages: dict[type, dict]) -> tuple[type, str]:
    cls = draw(st.sampled_from(list(stages)))
    names = [f.name for f in dataclasses.fields(cls)] + ["provenance", "not_a_field"]
    values = draw(st.dictionaries(st.sampled_from(names), yaml_values, max_size=6))
    text = draw(st.one_of(st.just(yaml.safe_dump(values)), st.text(max_size=60)))
    return cls, text


def _config_case(stages: dict[type, dict]) -> Callable[[tuple[type, str]], None]:
    from mghdata.cli.options import build_config

    def case(drawn: tuple[type, str]) -> None:
        cls, text = drawn
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "config.yaml"
            path.write_text(text, encoding="utf-8", errors="surrogatepass")
            try:
                config = build_config(cls, path, {}, **stages[cls])
            except BadArgumentError as exc:
                one_line(exc)
                return
            assert isinstance(config, cls)
    return case


def test_config_files_load_or_are_refused_in_one_line() -> None:
    stages = _stages()
    fuzz(config_files(stages), _config_case(stages), SMALL * 2)


@pytest.mark.slow
def test_config_files_load_or_are_refused_in_one_line_long() -> None:
    stages = _stages()
    fuzz(config_files(stages), _config_case(stages), LONG)


# --- scenario YAML --------------------------------------------------------------------------------------------

def _paths(obj: Any, prefix: tuple = ()) -> Iterator[tuple]:
    yield prefix
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        yield from _paths(value, (*prefix, key))


@st.composite
def scenario_files(draw: st.DrawFn, bases: list[dict], catalogue: dict) -> dict:
    """A built-in scenario (with the catalogue inline, sometimes) with a few of its keys changed, dropped or
    added."""
    data = copy.deepcopy(draw(st.sampled_from(bases)))
    if draw(st.booleans()):
        data.update(copy.deepcopy({"platforms": catalogue["platforms"], "weapons": catalogue["weapons"]}))
    paths = [p for p in _paths(data) if p]
    for _ in range(draw(st.integers(1, 4))):
        *parents, key = draw(st.sampled_from(paths))
        parent = data
        try:
            for step in parents:
                parent = parent[step]
            action = draw(st.sampled_from(["set", "drop", "add"]))
            if action == "set":
                parent[key] = draw(yaml_values)
            elif action == "drop":
                del parent[key]
            elif isinstance(parent, dict):
                parent[draw(st.text(max_size=5))] = draw(yaml_values)
        except (KeyError, IndexError, TypeError):
            pass  # an earlier change removed the way there
    return data


def _scenario_case(data: dict) -> None:
    from mghdata.tactical.scenario import scenario_from_dict
    from mghdata.tactical.sim import TacticalSim

    try:
        scenario = scenario_from_dict(data)
    except MghdataError as exc:
        one_line(exc)
        return
    sim = TacticalSim(scenario, 1)  # what the schema lets through, the simulator takes
    sim.reset(np.random.default_rng(0))


def _scenario_strategy() -> st.SearchStrategy:
    from mghdata.tactical.scenario import CATALOGUE, SCENARIO_DIR, _read_yaml

    bases = [_read_yaml(SCENARIO_DIR / f"{name}.yaml") for name in ("a2a-3v3", "a2g-3v3")]
    for base in bases:
        base.pop("defaults", None)  # its anchors are already resolved into the entities
    return scenario_files(bases, _read_yaml(CATALOGUE))


def test_scenario_files_load_or_are_refused_in_one_line() -> None:
    fuzz(_scenario_strategy(), _scenario_case, SMALL)


@pytest.mark.slow
def test_scenario_files_load_or_are_refused_in_one_line_long() -> None:
    fuzz(_scenario_strategy(), _scenario_case, LONG // 2)


def test_scenario_files_of_any_text_are_refused_in_one_line(tmp_path: Path) -> None:
    from mghdata.tactical.scenario import load_scenario

    def case(text: str) -> None:
        path = tmp_path / "s.yaml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            load_scenario(path)
        except MghdataError as exc:
            one_line(exc)

    fuzz(st.one_of(st.text(max_size=80), st.just("entities: " + "[" * 1500)), case, SMALL)


# --- what the fuzzers found (regressions) ----------------------------------------------------------------------

def test_a_tello_state_beyond_float32_is_refused_not_turned_into_infinity() -> None:
    packet = ";".join(f"{k}:{'1e300' if k == 'vgx' else v}" for k, v in GOOD_STATE.items())
    with pytest.raises(ValueError, match="not a Tello state packet"):
        parse_state(packet)


def test_the_tello_emulator_ignores_an_rc_of_a_400_digit_number() -> None:
    from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig

    emulator = TelloEmulator(TelloEmulatorConfig(camera_size=(64, 48)))
    emulator.flying = True
    emulator._rc(["1" + "0" * 400, "0", "0", "0"])  # was: OverflowError in the serving thread
    assert np.all(emulator.sim.dynamics.command == 0)


def test_tlog_import_makes_no_pose_of_nan_telemetry(tmp_path: Path) -> None:
    from mghdata.log.reader import FlightLogReader
    from mghdata.log.tlog import import_tlog

    mav = mavlink.MAVLink(None, 1, 1)
    records = [mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3),
               mavlink.MAVLink_local_position_ned_message(0, 1, 2, 3, 0, 0, 0),
               mavlink.MAVLink_attitude_message(0, float("nan"), 0, 0, 0, 0, 0),
               mavlink.MAVLink_attitude_message(0, 0.1, 0, 0, 0, 0, 0),
               mavlink.MAVLink_local_position_ned_message(0, float("inf"), 2, 3, 0, 0, 0),
               mavlink.MAVLink_attitude_message(0, 0.2, 0, 0, 0, 0, 0)]
    log = tmp_path / "nan.tlog"
    log.write_bytes(b"".join(struct.pack(">Q", 1_700_000_000_000_000 + i) + m.pack(mav)
                             for i, m in enumerate(records)))
    result = import_tlog(log, tmp_path / "out.mcap")
    assert result.poses == 2  # the NaN attitude makes none; the infinite position is not taken
    for message in FlightLogReader(tmp_path / "out.mcap").messages(["/vehicle/pose"]):
        pose = PoseInFrame()
        pose.ParseFromString(message.data)
        assert np.isfinite([pose.pose.position.x, pose.pose.orientation.w]).all()


@pytest.mark.parametrize("text", ["hidden: " + "[" * 600 + "]" * 600, "hidden: &x [*x]", "env_options: &x {a: *x}"])
def test_a_config_nested_too_deeply_or_made_of_itself_is_one_line(text: str, tmp_path: Path) -> None:
    from mghdata.cli.options import read_config
    from train.discrete import RLConfig

    path = tmp_path / "config.yaml"
    path.write_text(text)
    try:
        read_config(RLConfig, path)
    except BadArgumentError as exc:
        one_line(exc)


def test_a_scenario_key_with_a_newline_keeps_the_error_on_one_line() -> None:
    from mghdata.errors import BadInputError
    from mghdata.tactical.scenario import scenario_from_dict

    with pytest.raises(BadInputError) as err:
        scenario_from_dict({"entities": [], "weapons": {"\n": None}, "max_step\n": 1})
    one_line(err.value)
