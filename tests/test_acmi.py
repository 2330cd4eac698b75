"""Tacview ACMI from a tactical log: the file reads back by Tacview's documented ACMI 2.2 grammar, and its objects,
types, coalitions, positions and removals are the log's."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from test_cli import assert_one_line_error, run

from mghdata.log.reader import FlightLogReader
from mghdata.log.writer import FlightLogWriter
from mghdata.tactical.acmi import metres_per_degree, tactical_to_acmi
from mghdata.tactical.log import iter_tactical_episodes, record_tactical

# --- a parser of the documented grammar (https://www.tacview.net/documentation/acmi/en/) ----------------------


@dataclass
class AcmiObject:
    id: str
    props: dict[str, str] = field(default_factory=dict)
    t: list[float] = field(default_factory=list)
    created: float = 0.0
    removed: float | None = None


@dataclass
class Acmi:
    globals: dict[str, str] = field(default_factory=dict)
    objects: dict[str, AcmiObject] = field(default_factory=dict)
    events: list[tuple[float, list[str]]] = field(default_factory=list)
    frames: dict[float, dict[str, list[float]]] = field(default_factory=dict)
    """time -> every live object's T at the end of that frame (omitted components filled from earlier lines)."""
    shorthand_lines: int = 0
    """Object lines whose T left a component empty (unchanged)."""


def split_unescaped(line: str, sep: str = ",") -> list[str]:
    """Split at ``sep`` not preceded by the escape character; unescape ``\\,``."""
    parts = re.split(rf"(?<!\\){re.escape(sep)}", line)
    return [p.replace("\\,", ",") for p in parts]


def parse_acmi(text: str) -> Acmi:
    assert text.startswith("\ufeff"), "UTF-8 BOM (the format's tip)"
    lines = text[1:].split("\n")
    assert lines[0] == "FileType=text/acmi/tacview" and lines[1] == "FileVersion=2.2", lines[:2]
    assert lines[-1] == "" and all("\r" not in line for line in lines), "LF line ends, a final newline"
    acmi, t, live = Acmi(), None, {}

    def close_frame() -> None:
        if t is not None:
            acmi.frames[t] = {oid: list(obj.t) for oid, obj in live.items()}

    for line in lines[2:-1]:
        assert line, "no blank lines"
        if line.startswith("#"):
            close_frame()
            new_t = float(line[1:])
            assert t is None or new_t > t, "frames in time order"
            t = new_t
            continue
        assert t is not None or line.startswith("0,"), f"an object line before the first frame: {line}"
        if line.startswith("-"):
            oid = line[1:]
            assert re.fullmatch(r"[0-9a-f]+", oid) and oid in live, f"removal of an object not present: {line}"
            live.pop(oid).removed = t
            continue
        oid, *props = split_unescaped(line)
        assert re.fullmatch(r"0|[1-9a-f][0-9a-f]*", oid), f"hexadecimal id without leading zeros: {oid}"
        assert props, f"an object line without properties: {line}"
        for prop in props:
            key, sep, value = prop.partition("=")
            assert sep and re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", key), prop
            if oid == "0":
                if key == "Event":
                    acmi.events.append((t, value.split("|")))
                else:
                    acmi.globals[key] = value
                continue
            if oid not in acmi.objects:
                assert t is not None
                acmi.objects[oid] = live[oid] = AcmiObject(oid, created=t)
            obj = acmi.objects[oid]
            assert obj.removed is None, f"a line for {oid} after its removal"
            if key == "T":
                parts = value.split("|")
                assert len(parts) in (3, 5, 6, 9), f"T has 3, 5, 6 or 9 components: {value}"
                if not obj.t:
                    assert all(parts), f"the first T of {oid} gives every component"
                    obj.t = [float(p) for p in parts]
                else:
                    assert len(parts) == len(obj.t), "one T notation for an object's whole life"
                    acmi.shorthand_lines += any(p == "" for p in parts)
                    obj.t = [float(p) if p else old for p, old in zip(parts, obj.t)]
            else:
                obj.props[key] = value
    close_frame()
    return acmi


# --- fixtures --------------------------------------------------------------------------------------------------

SCENARIOS = {"a2g-3v2": 2, "a2a-3v3": 2}
"""Scenario -> episodes: ground units and aircraft, both destroyed in these seeded engagements."""


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def tactical_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("acmi") / f"{request.param}.mcap"
    record_tactical(request.param, path, SCENARIOS[request.param], "rules", seed=3, num_envs=2, image_every=0,
                    progress=False)
    return path


def episodes_of(path: Path) -> list:
    return list(iter_tactical_episodes(FlightLogReader(path)))


def to_metres(acmi: Acmi, t: list[float]) -> tuple[float, float, float]:
    """T's longitude and latitude are offsets from the reference point (the format's rule): back to local metres."""
    m_lat, m_lon = metres_per_degree(float(acmi.globals["ReferenceLatitude"]))
    return t[0] * m_lon, t[1] * m_lat, t[2]


# --- tests -----------------------------------------------------------------------------------------------------

def test_metres_per_degree_is_the_ellipsoids() -> None:
    m_lat, m_lon = metres_per_degree(36.0)
    assert m_lat == pytest.approx(110_950, abs=30)   # published WGS-84 figures at 36 degrees
    assert m_lon == pytest.approx(90_190, abs=30)
    assert metres_per_degree(0.0)[1] == pytest.approx(111_319.5, abs=1)


def test_acmi_objects_positions_and_removals_match_the_log(tactical_log: Path, tmp_path: Path) -> None:
    episode = episodes_of(tactical_log)[0]
    out = tmp_path / "episode.acmi"
    summary = tactical_to_acmi(tactical_log, out)
    acmi = parse_acmi(out.read_text(encoding="utf-8"))

    # the global object: reference time and point, title, source
    g = acmi.globals
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", g["ReferenceTime"])
    assert -90 < float(g["ReferenceLatitude"]) < 90 and -180 < float(g["ReferenceLongitude"]) < 180
    assert tactical_log.stem in g["Title"] and "episode 0" in g["Title"] and g["DataSource"].startswith("mghdata")

    # objects: one per entity, with the log's type, coalition and colour
    start = {e["name"]: e for e in episode.frames[0]["entities"]}
    entities = {o.props["CallSign"]: o for o in acmi.objects.values() if "Weapon" not in o.props["Type"]}
    assert set(entities) == set(start) and summary.objects == len(start)
    for name, obj in entities.items():
        tags = set(obj.props["Type"].split("+"))
        assert tags >= ({"Air", "FixedWing"} if start[name]["kind"] == "air" else {"Ground", "AntiAircraft"})
        assert (obj.props["Coalition"], obj.props["Color"]) == \
            {"blue": ("Allies", "Blue"), "red": ("Enemies", "Red")}[start[name]["side"]]
    kinds = {start[n]["kind"] for n in entities}
    assert kinds == ({"air", "ground"} if tactical_log.stem.startswith("a2g") else {"air"})

    # missiles: one weapon object per launch, of the shooter's coalition, parented to it
    missiles = [o for o in acmi.objects.values() if "Weapon" in o.props["Type"]]
    launches = [ev for ev in episode.events if ev["type"] == "launch"]
    assert len(missiles) == len(launches) == summary.missiles > 0
    ids = {o.props["CallSign"]: oid for oid, o in ((o.id, o) for o in entities.values())}
    for m in missiles:
        assert set(m.props["Type"].split("+")) >= {"Weapon", "Missile"} and len(m.t) == 3
        shooter = next(n for n, oid in ids.items() if oid == m.props["Parent"])
        assert m.props["Coalition"] == entities[shooter].props["Coalition"]
    assert sorted((o.props["Parent"], o.props["LockedTarget"]) for o in missiles) == \
        sorted((ids[ev["shooter"]], ids[ev["target"]]) for ev in launches)

    # every frame: the live entities and missiles, where the log has them (metres, heading)
    times = [float(f["time_s"]) for f in episode.frames]
    assert sorted(acmi.frames) == times and acmi.shorthand_lines > 0
    for frame in episode.frames:
        state = acmi.frames[float(frame["time_s"])]
        alive = {e["name"]: e for e in frame["entities"] if e["alive"]}
        assert {n for n, oid in ids.items() if oid in state} == set(alive)
        for name, e in alive.items():
            t = state[ids[name]]
            x, y, z = to_metres(acmi, t)
            assert (x, y, z) == pytest.approx(tuple(e["position"]), abs=0.3), (name, frame["step"])
            compass = (90.0 - math.degrees(e["heading"])) % 360.0
            assert abs(math.remainder(t[5] - compass, 360.0)) < 0.06, (name, frame["step"])
        flying = sorted(to_metres(acmi, t) for oid, t in state.items() if len(t) == 3)
        logged = sorted(tuple(m["position"]) for m in frame["missiles"])
        assert np.allclose(np.reshape(flying, (-1, 3)), np.reshape(logged, (-1, 3)), atol=0.3), frame["step"]

    # destroyed entities: a Destroyed event and a removal at the step they died, nothing after
    died = {}
    for frame in episode.frames:
        for e in frame["entities"]:
            if not e["alive"] and e["name"] not in died:
                died[e["name"]] = float(frame["time_s"])
    assert died and sorted(died) == sorted(summary.destroyed)
    destroyed_events = {fields[1]: t for t, fields in acmi.events if fields[0] == "Destroyed"}
    for name, obj in entities.items():
        assert obj.removed == died.get(name), name
        assert destroyed_events.get(obj.id) == died.get(name), name
    kills = {ev["target"] for ev in episode.events if ev["type"] == "kill"}
    assert kills == set(died)


def test_acmi_of_a_chosen_episode_through_the_cli(capsys: pytest.CaptureFixture, tactical_log: Path,
                                                  tmp_path: Path) -> None:
    second = episodes_of(tactical_log)[1]
    out = tmp_path / "second.acmi"
    code, stdout, err = run(capsys, "convert", str(tactical_log), "--to", "acmi", "--episodes", "1", "-o", str(out))
    assert code == 0, err
    assert "episode 1" in stdout and str(out) in stdout
    acmi = parse_acmi(out.read_text(encoding="utf-8"))
    assert "episode 1" in acmi.globals["Title"] and len(acmi.frames) == len(second.frames)

    code, _, err = run(capsys, "convert", str(tactical_log), "--to", "acmi", "--episodes", "1", "-o", str(out))
    assert_one_line_error(code, err, "exists", "--overwrite")
    code, _, err = run(capsys, "convert", str(tactical_log), "--to", "acmi", "--episodes", "7", "-o",
                       str(tmp_path / "none.acmi"))
    assert_one_line_error(code, err, "no episode 7", "0..1")
    assert not (tmp_path / "none.acmi").exists()


def test_a_log_that_is_not_tactical_is_one_error_line(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    flight = tmp_path / "room.mcap"
    with FlightLogWriter(flight, {"source": "sim", "vehicle": "sim"}):
        pass
    out = tmp_path / "room.acmi"
    code, _, err = run(capsys, "convert", str(flight), "--to", "acmi", "-o", str(out))
    assert_one_line_error(code, err, "room.mcap", "not a tactical log")
    assert not out.exists()
