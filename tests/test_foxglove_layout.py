"""Foxglove views: every shipped layout names only topics its kind of log has, the layouts install as package data,
and the tactical and coverage logs' 3-D scenes are valid ``foxglove.SceneUpdate`` messages of their entities."""

from __future__ import annotations

import json
import math
import tomllib
from collections import defaultdict
from fnmatch import fnmatch
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from test_cli import run

from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.log import baseline_pilot, record_coverage
from mghdata.coverage.sim import CoverageConfig
from mghdata.log import foxglove
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import SCENE_SCHEMA, TOPIC_COVERAGE, TOPIC_SCENE, TOPIC_SCENE_SENSORS, TOPIC_TACTICAL_ENTITIES
from mghdata.tactical.log import record_tactical

ROOT = Path(__file__).resolve().parents[1]
PANEL_TYPES = {"3D", "Image", "Plot", "RawMessages"}


def record_flight(path: Path) -> None:
    from mghdata.quadroom.pilots import ExpertPilot
    from mghdata.quadroom.room import CameraSpec
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad

    vehicle = SimQuad(SimConfig(camera=CameraSpec(64, 48), camera_fps=5.0))
    record(vehicle, ExpertPilot(), path, RecordBudget(episodes=1, max_steps=10), seed=1, progress=False)


def record_tactical_log(path: Path) -> None:
    record_tactical("a2g-3v2", path, 1, "rules", seed=3, num_envs=1, max_steps=90, image_every=1, image_size=64,
                    progress=False)


def record_coverage_log(path: Path) -> None:
    env = CoverageEnv(CoverageConfig.preset("li2019", users_per_group=3, episode_steps=6))
    record_coverage(env, baseline_pilot("gradient"), path, 1, seed=0, pilot_name="gradient")


RECORDERS = {"flight": record_flight, "tactical": record_tactical_log, "coverage": record_coverage_log}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("foxglove")
    out = {}
    for kind, recorder in RECORDERS.items():
        out[kind] = folder / f"{kind}.mcap"
        recorder(out[kind])
    return out


def topics_of(path: Path) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for msg in FlightLogReader(path).messages():
        counts[msg.topic] += 1
    return counts


@pytest.mark.parametrize("kind", foxglove.LAYOUT_KINDS)
def test_layout_names_only_topics_its_log_has(kind: str, logs: dict[str, Path], capsys: pytest.CaptureFixture,
                                              tmp_path: Path) -> None:
    out = tmp_path / "layout.json"
    code, stdout, err = run(capsys, "foxglove-layout", "--kind", kind, "-o", str(out))
    assert code == 0, err
    layout = json.loads(out.read_text())
    assert layout == foxglove.layout(kind) and str(out) in stdout
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    placed = list(foxglove.layout_panels(layout["layout"]))
    assert sorted(placed) == sorted(layout["configById"]), "the tree places every configured panel once"
    assert {panel.split("!")[0] for panel in placed} == PANEL_TYPES
    present = topics_of(logs[kind])
    named = foxglove.layout_topics(layout)
    for panel, topics in named.items():
        assert topics, f"{panel} names no topic"
        assert topics <= set(present), (panel, topics - set(present))
    if kind != "flight":
        assert TOPIC_SCENE in set().union(*named.values())


def test_layouts_and_scene_schema_install_as_package_data() -> None:
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["mghdata.log"]
    folder = ROOT / "mghdata" / "log"
    shipped = [p.relative_to(folder).as_posix() for sub in ("layouts", "foxglove_schemas")
               for p in (folder / sub).iterdir()]
    assert {f"layouts/{k}.json" for k in foxglove.LAYOUT_KINDS} <= set(shipped)
    for name in shipped:
        assert any(fnmatch(name, pattern) for pattern in patterns), name


def scene_messages(path: Path) -> tuple[FlightLogReader, dict[str, list]]:
    reader = FlightLogReader(path)
    by_topic: dict[str, list] = defaultdict(list)
    for msg in reader.messages():
        by_topic[msg.topic].append(msg)
    return reader, by_topic


def check_scene_schema(reader: FlightLogReader, messages: list) -> None:
    """Every message validates against the schema the log carries, which is Foxglove's."""
    assert messages and {m.schema_name for m in messages} == {SCENE_SCHEMA}
    (record,) = [s for s in reader.schemas.values() if s.name == SCENE_SCHEMA]
    schema = json.loads(record.data)
    assert record.encoding == "jsonschema" and schema == foxglove.json_schema("SceneUpdate")
    validator = jsonschema.validators.validator_for(schema)(schema)
    for msg in messages:
        errors = [e.message for e in validator.iter_errors(msg.json())]
        assert not errors, (msg.topic, msg.log_time_ns, errors[:3])


def test_tactical_scene_draws_every_live_entity_missile_and_radar(logs: dict[str, Path]) -> None:
    reader, by_topic = scene_messages(logs["tactical"])
    check_scene_schema(reader, by_topic[TOPIC_SCENE] + by_topic[TOPIC_SCENE_SENSORS])
    frames = by_topic[TOPIC_TACTICAL_ENTITIES]
    assert len(by_topic[TOPIC_SCENE]) == len(by_topic[TOPIC_SCENE_SENSORS]) == len(frames)
    recording = reader.recording()
    has_radar = {e["name"] for e in recording["entities"] if e["radar_range_m"] > 0}
    for frame_msg, scene_msg, sensor_msg in zip(frames, by_topic[TOPIC_SCENE], by_topic[TOPIC_SCENE_SENSORS]):
        frame, scene, sensors = frame_msg.json(), scene_msg.json(), sensor_msg.json()
        assert scene_msg.log_time_ns == frame_msg.log_time_ns
        assert scene["deletions"][0]["type"] == foxglove.DELETE_ALL
        alive = {e["name"]: e for e in frame["entities"] if e["alive"]}
        drawn = {s["id"]: s for s in scene["entities"]}
        assert set(drawn) == set(alive) | {f"missile/{m['id']}" for m in frame["missiles"]}
        for name, e in alive.items():
            primitive = (drawn[name]["cubes"] if e["kind"] == "ground" else drawn[name]["arrows"])[0]
            position = primitive["pose"]["position"]
            assert (position["x"], position["y"]) == pytest.approx(tuple(e["position"][:2]), abs=0.01)
            assert drawn[name]["frame_id"] == "map" and drawn[name]["texts"][0]["text"].startswith(name)
        assert {s["id"] for s in sensors["entities"]} == \
            {f"{n}/radar" for n, e in alive.items() if e["radar_on"] and n in has_radar}
        for volume in sensors["entities"]:
            (shape,) = volume["cylinders"] + volume["spheres"]
            assert shape["color"]["a"] < 0.2, "radar volumes are translucent"


def test_coverage_scene_draws_uavs_and_users(logs: dict[str, Path]) -> None:
    reader, by_topic = scene_messages(logs["coverage"])
    check_scene_schema(reader, by_topic[TOPIC_SCENE])
    states = by_topic[TOPIC_COVERAGE]
    assert len(states) == len(by_topic[TOPIC_SCENE]) == 6
    cell = reader.recording()["environment"]["cell_size_m"]
    for state_msg, scene_msg in zip(states, by_topic[TOPIC_SCENE]):
        state, scene = state_msg.json(), scene_msg.json()
        drawn = {s["id"]: s for s in scene["entities"]}
        assert set(drawn) == {"arena", "users"} | {f"uav{i}" for i in range(len(state["uav_cells"]))}
        for i, (cx, cy) in enumerate(state["uav_cells"]):
            p = drawn[f"uav{i}"]["cubes"][0]["pose"]["position"]
            assert (p["x"], p["y"]) == pytest.approx((cx * cell, cy * cell))
        users = drawn["users"]["spheres"]
        assert len(users) == len(state["user_cells"])
        red = sum(1 for u in users if u["color"]["r"] > u["color"]["g"])
        assert red == state["outages"]


def rotate(q: dict, v: tuple[float, float, float]) -> tuple[float, ...]:
    """``v`` turned by unit quaternion ``q`` (q v q*)."""
    w, u = q["w"], np.array([q["x"], q["y"], q["z"]])
    v = np.asarray(v, float)
    return tuple(2 * u.dot(v) * u + (w * w - u.dot(u)) * v + 2 * w * np.cross(u, v))


@pytest.mark.parametrize("yaw, pitch", [(0.0, 0.0), (1.2, 0.3), (-2.5, -0.4), (3.0, 0.0)])
def test_poses_point_arrows_along_heading_and_climb_and_cones_along_heading(yaw: float, pitch: float) -> None:
    arrow = foxglove.pose(0, 0, 0, yaw, pitch)["orientation"]
    expected = (math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch))
    assert rotate(arrow, (1, 0, 0)) == pytest.approx(expected, abs=1e-5)
    cone = foxglove.along(0, 0, 0, yaw)["orientation"]
    assert rotate(cone, (0, 0, 1)) == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0), abs=1e-5)
