"""A tactical log's engagement as a Tacview flight recording: ``mghdata convert LOG.mcap --to acmi -o OUT.acmi``.

The file is ACMI 2.2 text as Tacview documents it ("Technical Reference – ACMI flight recordings 2.2",
https://www.tacview.net/documentation/acmi/en/): the two header lines ``FileType=text/acmi/tacview`` and
``FileVersion=2.2``; global properties on object ``0`` (``ReferenceTime``, ``ReferenceLongitude``,
``ReferenceLatitude``, ``Title``, ``DataSource``, ...); then frames, each a ``#seconds`` line (relative to
``ReferenceTime``) followed by object lines ``id,Prop=value,...`` (ids hexadecimal, no prefix), removals ``-id``
and events ``0,Event=Type|id|...|text``. UTF-8 with a BOM, LF line ends, commas in text escaped as ``\\,``.

- Aircraft (``Type=Air+FixedWing``) and ground units (``Type=Ground+Heavy+Armor+Vehicle+AntiAircraft``) are
  created at their first frame with ``Name`` (the nearest Tacview database name, so it draws its model),
  ``CallSign`` (the entity's name in the log), ``Coalition`` (``Allies`` blue, ``Enemies`` red), ``Color``
  (``Blue``/``Red``), radar range and beam width; ``Health`` (1 - damage/3) and ``RadarMode`` change with the log.
- ``T=lon|lat|alt|roll|pitch|yaw``: degrees and metres. Components that did not change since the object's last
  line are left empty (``T=|19.1|`` ...), as the format allows; an object with nothing new has no line.
  The log has position, heading and speed only: yaw is the compass heading, pitch the climb angle between
  neighbouring steps, roll the bank of a coordinated turn at the logged turn rate (tan roll = v·ω/g).
- Missiles are ``Type=Weapon+Missile`` objects with ``T=lon|lat|alt``, ``Parent`` (the shooter) and
  ``LockedTarget``; each flight gets its own id (the log reuses missile slots) and is removed (``-id``) when it
  ends. A destroyed entity gets ``0,Event=Destroyed|id|text`` and is removed at the step it died; launches, hits
  and misses are ``Message`` events naming shooter and target, so they show in Tacview's event log.

Positions: the simulator works in flat local metres (x east, y north, altitude above a flat ground). They are
placed about :data:`REFERENCE` over open sea (Ionian Sea), so altitude above ground is altitude above mean sea
level exactly, by a flat-earth conversion: degrees = metres / (metres per degree at the reference latitude,
WGS-84 meridional and prime-vertical radii). Over an engagement's 100 km that distorts east-west distances by
at most tan(lat)·Δy/R, about 1 % 80 km north of the reference point, and leaves altitudes exact.

One file is one episode: Tacview replays one battlefield on one timeline, and every episode starts over from
the scenario's start positions, so episodes in one file would show aircraft jumping back to their starts and
mix the shot logs of unrelated engagements. ``--episodes N`` picks which (default: the log's first).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mghdata import __version__
from mghdata.errors import BadArgumentError, BadInputError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_TACTICAL_ENTITIES, TOPIC_TACTICAL_EVENTS
from mghdata.outputs import check_output, staged_output
from mghdata.tactical.log import TacticalEpisode, check_tactical_log, iter_tactical_episodes
from mghdata.tactical.scene import flight_path_angles

REFERENCE = (36.0, 19.0)
"""(latitude, longitude) of the simulator's origin: the Ionian Sea, about 250 km from the nearest coast, so the
terrain under the whole engagement is sea level."""
REFERENCE_TIME = "2020-06-21T10:00:00Z"
"""Episode start (UTC): near noon local solar time at the reference point, so Tacview's 3-D view is in daylight."""
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
G = 9.80665
MAX_ROLL_DEG = 85.0
ENTITY_ID_BASE = 0x101
MISSILE_ID_BASE = 0x1001

TYPES = {"air": "Air+FixedWing", "ground": "Ground+Heavy+Armor+Vehicle+AntiAircraft", "missile": "Weapon+Missile"}
COALITIONS = {"blue": ("Allies", "Blue"), "red": ("Enemies", "Red")}
TACVIEW_NAMES = {"F-22": "F-22A", "F-16": "F-16C", "MiG-29": "MiG-29A", "ZSU-23-4": "ZSU-23-4 Shilka",
                 "SA-8": "SA-8 Gecko", "AIM-120": "AIM-120C", "AIM-9": "AIM-9M"}
"""The simulator's generic platforms by the names Tacview's object database knows; others keep their own."""


@dataclass
class AcmiConversion:
    path: Path
    episode: int
    episodes: list[int]
    """Every episode in the log."""
    outcome: str
    frames: int = 0
    objects: int = 0
    """Aircraft and ground units."""
    missiles: int = 0
    destroyed: list[str] = field(default_factory=list)
    duration_s: float = 0.0


def metres_per_degree(latitude: float) -> tuple[float, float]:
    """(metres per degree of latitude, per degree of longitude) at ``latitude`` on the WGS-84 ellipsoid."""
    s = math.sin(math.radians(latitude))
    w = 1.0 - WGS84_E2 * s * s
    meridional, prime_vertical = WGS84_A * (1.0 - WGS84_E2) / w ** 1.5, WGS84_A / math.sqrt(w)
    return math.radians(1.0) * meridional, math.radians(1.0) * prime_vertical * math.cos(math.radians(latitude))


def tactical_to_acmi(log: str | Path, output: str | Path, episode: int | None = None, overwrite: bool = False,
                     reference: tuple[float, float] = REFERENCE) -> AcmiConversion:
    """Write episode ``episode`` (default: the first) of tactical log ``log`` as Tacview ACMI 2.2 text."""
    check_output(output, overwrite, [log])   # before reading the log: fail fast
    reader = FlightLogReader(log)
    recording = check_tactical_log(reader)
    indices = [ep.index for ep in iter_tactical_episodes(reader, ())]
    if not indices:
        raise BadInputError("has no episodes", reader.path)
    episode = indices[0] if episode is None else episode
    if episode not in indices:
        raise BadArgumentError(f"{reader.path}: no episode {episode} (the log has episodes "
                               f"{min(indices)}..{max(indices)}); choose one with --episodes N")
    ep = next(iter_tactical_episodes(reader, (TOPIC_TACTICAL_ENTITIES, TOPIC_TACTICAL_EVENTS), episodes=[episode]))
    summary = AcmiConversion(Path(output), episode, indices, ep.outcome)
    with staged_output(output, overwrite, inputs=[log]) as staging, \
            open(staging, "w", encoding="utf-8-sig", newline="\n") as f:
        for line in acmi_lines(ep, recording, reference, summary):
            f.write(line + "\n")
    return summary


def acmi_lines(ep: TacticalEpisode, recording: dict, reference: tuple[float, float] = REFERENCE,
               summary: AcmiConversion | None = None) -> Iterator[str]:
    """The ACMI text of one episode, line by line (``summary``, if given, is filled in on the way)."""
    summary = summary or AcmiConversion(Path(), ep.index, [ep.index], ep.outcome)
    lat0, lon0 = reference
    m_lat, m_lon = metres_per_degree(lat0)
    scene = {e["name"]: e for e in recording.get("entities", [])}
    dt = float(recording.get("dt_s", 1.0))
    end = ep.end or {}
    yield "FileType=text/acmi/tacview"
    yield "FileVersion=2.2"
    for key, value in (
            ("ReferenceTime", REFERENCE_TIME), ("ReferenceLongitude", _num(lon0, 7)),
            ("ReferenceLatitude", _num(lat0, 7)),
            ("DataSource", f"mghdata {recording.get('software_version', __version__)} tactical simulator"),
            ("DataRecorder", f"mghdata {__version__} convert --to acmi"),
            ("Title", f"{recording.get('scenario', 'tactical')} episode {ep.index}"),
            ("Category", "Air combat training (simulated)"),
            ("Briefing", recording.get("scenario_description", "")),
            ("Debriefing", f"{ep.outcome} after {ep.steps} steps of {dt:g} s; enemies destroyed "
                           f"{end.get('enemies_destroyed', '?')}, agents destroyed {end.get('agents_destroyed', '?')}"),
            ("Comments", f"pilot {recording.get('pilot')}, seed {recording.get('seed')}; local metres placed about "
                         f"the reference point by a flat-earth conversion (mghdata.tactical.acmi)")):
        if value:
            yield f"0,{key}={_text(str(value))}"

    names = [e["name"] for e in ep.frames[0]["entities"]] if ep.frames else []
    ids = {name: f"{ENTITY_ID_BASE + i:x}" for i, name in enumerate(names)}
    shown: dict[str, dict] = {}   # object id -> last written values (T components and properties)
    missile_ids: dict[int, tuple[str, float, str, str]] = {}   # slot -> (object id, flight time, shooter, target)
    events: dict[int, list[dict]] = {}
    for ev in ep.events:
        events.setdefault(int(ev["step"]), []).append(ev)

    def lon_lat(x: float, y: float) -> tuple[str, str]:
        return _num(x / m_lon, 7), _num(y / m_lat, 7)

    for k, frame in enumerate(ep.frames):
        yield f"#{_num(float(frame.get('time_s', k * dt)), 2)}"
        summary.frames += 1
        angles = _attitudes(ep.frames[k - 1] if k else None, frame,
                            ep.frames[k + 1] if k + 1 < len(ep.frames) else None, dt)
        for e in frame["entities"]:
            oid = ids.setdefault(e["name"], f"{ENTITY_ID_BASE + len(ids):x}")
            if not e["alive"]:
                if oid in shown:
                    del shown[oid]
                    summary.destroyed.append(e["name"])
                    kill = next((ev for ev in events.get(k, ()) if ev["type"] == "kill" and ev["target"] == e["name"]),
                                None)
                    by = f" by {kill['shooter']} ({kill['weapon']})" if kill and kill.get("shooter") else ""
                    yield f"0,Event=Destroyed|{oid}|{_event_text(e['name'] + ' destroyed' + by)}"
                    yield f"-{oid}"
                continue
            x, y, z = e["position"]
            roll, pitch, yaw = angles[e["name"]]
            values = [*lon_lat(x, y), _num(z, 1), _num(roll, 1), _num(pitch, 1), _num(yaw, 1)]
            props = {"Health": _num(1.0 - min(int(e["damage"]), 3) / 3.0, 2)}
            info = scene.get(e["name"], {})
            if float(info.get("radar_range_m", 0.0)) > 0:
                props["RadarMode"] = "1" if e.get("radar_on") else "0"
            if oid not in shown:
                summary.objects += 1
                coalition, colour = COALITIONS.get(e["side"], (e["side"].title(), "Violet"))
                fixed = {"Type": TYPES.get(e.get("kind", "air"), TYPES["air"]),
                         "Name": _text(TACVIEW_NAMES.get(e["type"], e["type"])), "CallSign": _text(e["name"]),
                         "Coalition": coalition, "Color": colour}
                if e.get("intelligent"):
                    fixed["Importance"] = "1"
                if float(info.get("radar_range_m", 0.0)) > 0:
                    fixed["RadarRange"] = _num(float(info["radar_range_m"]), 0)
                    fixed["RadarHorizontalBeamwidth"] = _num(2 * math.degrees(float(info["radar_half_fov_rad"])), 1)
                yield _object_line(oid, values, None, {**fixed, **props})
            else:
                line = _object_line(oid, values, shown[oid]["T"], props, shown[oid]["props"])
                if line:
                    yield line
            shown[oid] = {"T": values, "props": props}

        live = {}
        for m in frame.get("missiles", ()):
            slot, t_flight = int(m["id"]), float(m["flight_time_s"])
            previous = missile_ids.get(slot)
            same = previous is not None and t_flight >= previous[1] and previous[2:] == (m["shooter"], m["target"])
            if previous is not None and not same:
                yield f"-{previous[0]}"
                shown.pop(previous[0], None)
            oid = previous[0] if same else f"{MISSILE_ID_BASE + summary.missiles:x}"
            x, y, z = m["position"]
            values = [*lon_lat(x, y), _num(z, 1)]
            if not same:
                summary.missiles += 1
                shooter = next((e for e in frame["entities"] if e["name"] == m["shooter"]), {"side": ""})
                coalition, colour = COALITIONS.get(shooter["side"], ("Neutrals", "Violet"))
                props = {"Type": TYPES["missile"], "Name": _text(TACVIEW_NAMES.get(m["weapon"], m["weapon"])),
                         "Coalition": coalition, "Color": colour}
                if m["shooter"] in ids:
                    props["Parent"] = ids[m["shooter"]]
                if m["target"] in ids:
                    props["LockedTarget"] = ids[m["target"]]
                yield _object_line(oid, values, None, props)
            else:
                line = _object_line(oid, values, shown[oid]["T"], {}, {})
                if line:
                    yield line
            shown[oid] = {"T": values, "props": {}}
            live[slot] = (oid, t_flight, m["shooter"], m["target"])
        for slot, previous in list(missile_ids.items()):
            if slot not in live:
                yield f"-{previous[0]}"
                shown.pop(previous[0], None)
        missile_ids = live

        burst = False
        for ev in events.get(k, ()):
            gun_miss = burst and ev["type"] == "miss"
            burst = ev["type"] == "burst"
            message = "" if gun_miss else _event_message(ev)
            if message:
                who = "|".join(ids[n] for n in (ev.get("shooter"), ev.get("target")) if n in ids)
                yield f"0,Event=Message|{who}|{_event_text(message)}" if who else \
                    f"0,Event=Message|{_event_text(message)}"
    summary.duration_s = float(ep.frames[-1].get("time_s", (len(ep.frames) - 1) * dt)) if ep.frames else 0.0


def _object_line(oid: str, values: list[str], before: list[str] | None, props: dict[str, str],
                 props_before: dict[str, str] | None = None) -> str:
    """``id,T=...,Prop=...``: T components equal to ``before`` left empty; only properties that changed."""
    t = values if before is None else [v if v != b else "" for v, b in zip(values, before)]
    changed = {k: v for k, v in props.items() if props_before is None or props_before.get(k) != v}
    if not any(t) and not changed:
        return ""
    parts = [oid] + ([f"T={'|'.join(t)}"] if any(t) else []) + [f"{k}={v}" for k, v in changed.items()]
    return ",".join(parts)


def _attitudes(previous: dict | None, current: dict, following: dict | None, dt: float
               ) -> dict[str, tuple[float, float, float]]:
    """(roll, pitch, yaw) in degrees, Tacview's conventions: roll right and pitch up positive, yaw the compass
    heading (clockwise from true north). Ground units stand level."""
    before = {e["name"]: e for e in previous["entities"]} if previous else {}
    after = {e["name"]: e for e in following["entities"]} if following else {}
    climb = flight_path_angles(previous, current, following, dt)
    out = {}
    for e in current["entities"]:
        yaw = round((90.0 - math.degrees(e["heading"])) % 360.0, 1) % 360.0   # never "360"
        a, b = before.get(e["name"], e), after.get(e["name"], e)
        span = dt * ((a is not e) + (b is not e))
        if e.get("kind") == "ground" or span == 0:
            out[e["name"]] = (0.0, 0.0, yaw)
            continue
        speed = max(float(e["speed"]), 1.0)
        pitch = math.degrees(climb[e["name"]])
        turn = math.remainder(b["heading"] - a["heading"], math.tau) / span   # ENU: counter-clockwise positive
        roll = max(-MAX_ROLL_DEG, min(MAX_ROLL_DEG, math.degrees(math.atan(speed * -turn / G))))
        out[e["name"]] = (roll, pitch, yaw)
    return out


def _event_message(ev: dict) -> str:
    shooter, target, weapon = ev.get("shooter"), ev.get("target"), ev.get("weapon")
    if ev["type"] == "launch":
        return f"{shooter} launches {weapon} at {target} ({float(ev.get('range_m', 0)) / 1000:.1f} km)"
    if ev["type"] == "hit":
        return f"{target} hit by {shooter}'s {weapon} (damage {ev.get('damage')})"
    if ev["type"] == "miss":
        return f"{shooter}'s {weapon} misses {target} ({ev.get('reason')})"
    return ""   # bursts (their hit or miss follows; a gun's misses, one a second, are left out) and kills (the
    #             Destroyed event says them)


def _num(v: float, digits: int) -> str:
    text = f"{v:.{digits}f}".rstrip("0").rstrip(".") if digits else f"{v:.0f}"
    return "0" if text in ("-0", "") else text


def _text(s: str) -> str:
    """A text property value: commas escaped (the format's rule), line ends as spaces."""
    return " ".join(s.splitlines()).replace(",", "\\,")


def _event_text(s: str) -> str:
    """An event's text, the last ``|`` field: no ``|`` inside it."""
    return _text(s.replace("|", "/"))
