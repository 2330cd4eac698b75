"""A tactical step as Foxglove 3D-panel entities: ``/scene`` (aircraft, ground units, missiles) and
``/scene/sensors`` (radar volumes), in the ``map`` frame (ENU metres, as ``/tactical/entities``).

An engagement spans about 100 km while an aircraft is 15 m long, so shapes are drawn larger than life to be
seen from the whole-engagement view: an aircraft is a 2.5 km arrow along its heading and climb angle, a ground
unit a 600 m block with a 1.5 km arrow for its turret, a missile a 300 m ball; labels keep their size on
screen, and a thin line drops from each aircraft to the ground so its altitude reads in 3-D. Destroyed
entities and finished missiles are not drawn (every message is the whole scene of its step).

A radar that is on is a translucent volume of its range and field of view: a cone opening along the heading
with slant length = range (apex at the unit, height ``range·cos(half FOV)``) for a sector radar, a sphere for
one that sees all round (half FOV of 90° or more, where a cone no longer fits).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mghdata.log import foxglove as fx

FRAME = "map"
AIRCRAFT_LENGTH_M = 2500.0
GROUND_SIZE_M = 600.0
MISSILE_SIZE_M = 300.0
SIDE_RGB = {"blue": (0.16, 0.37, 0.84), "red": (0.80, 0.18, 0.16)}
"""The replay's side colours (:mod:`.render`), 0-1."""
AGENT_RGB = (0.0, 0.75, 0.95)
"""Intelligent agents (the learner's aircraft) stand out from the rest of their side."""
SENSOR_ALPHA = 0.07


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> dict:
    return fx.rgba(*rgb, a)


def flight_path_angles(previous: dict | None, current: dict, following: dict | None, dt: float) -> dict[str, float]:
    """Each entity's climb angle (rad, nose up positive) from its altitude change over the neighbouring steps."""
    out = {}
    before = {e["name"]: e for e in previous["entities"]} if previous else {}
    after = {e["name"]: e for e in following["entities"]} if following else {}
    for e in current["entities"]:
        a, b = before.get(e["name"], e), after.get(e["name"], e)
        steps = (a is not e) + (b is not e)
        run = max(e["speed"], 1.0) * dt * max(steps, 1)
        out[e["name"]] = math.atan2(b["position"][2] - a["position"][2], run) if steps else 0.0
    return out


def scene_messages(frame: dict, t_ns: int, scene: Sequence[dict], pitch: dict[str, float] | None = None
                   ) -> tuple[dict, dict]:
    """``(/scene, /scene/sensors)`` bodies of one ``/tactical/entities`` frame; ``scene`` is the recording's
    ``entities`` list (radar range and field of view), ``pitch`` each entity's climb angle (rad)."""
    radar = {s["name"]: (float(s.get("radar_range_m", 0.0)), float(s.get("radar_half_fov_rad", 0.0))) for s in scene}
    pitch = pitch or {}
    things, sensors = [], []
    side_of = {e["name"]: e["side"] for e in frame["entities"]}
    for e in frame["entities"]:
        if not e["alive"]:
            continue
        x, y, z = e["position"]
        rgb = AGENT_RGB if e.get("intelligent") else SIDE_RGB[e["side"]]
        colour = _colour(rgb)
        meta = {"type": e["type"], "side": e["side"], "damage": e["damage"], "speed_m_s": e["speed"],
                "radar_on": e.get("radar_on", False), "jammer_on": e.get("jammer_on", False)}
        label = e["name"] + (f" d{e['damage']}" if e["damage"] else "") + (" J" if e.get("jammer_on") else "")
        if e.get("kind") == "ground":
            h = GROUND_SIZE_M / 2
            things.append(fx.entity(
                t_ns, e["name"], FRAME, meta,
                cubes=[{"pose": fx.pose(x, y, z + h / 2, e["heading"]), "size": fx.vector(2 * h, 2 * h, h),
                        "color": colour}],
                arrows=[_arrow(x, y, z + h, e.get("turret", e["heading"]), 0.0, 0.6 * AIRCRAFT_LENGTH_M, colour)],
                texts=[fx.text(x, y, z + 2 * h, label, colour)]))
        else:
            things.append(fx.entity(
                t_ns, e["name"], FRAME, meta,
                arrows=[_arrow(x, y, z, e["heading"], pitch.get(e["name"], 0.0), AIRCRAFT_LENGTH_M, colour)],
                lines=[fx.segments([(x, y, z), (x, y, 0.0)], _colour(rgb, 0.35), 1.0)],
                texts=[fx.text(x, y, z + 0.6 * AIRCRAFT_LENGTH_M, label, colour)]))
        rng, half = radar.get(e["name"], (0.0, 0.0))
        if e.get("radar_on") and rng > 0 and half > 0:
            sensors.append(fx.entity(t_ns, f"{e['name']}/radar", FRAME, {"range_m": rng, "half_fov_deg":
                                                                      round(math.degrees(half), 1)},
                                     **_radar_volume(x, y, z, e["heading"], rng, half, _colour(rgb, SENSOR_ALPHA))))
    for m in frame.get("missiles", ()):
        x, y, z = m["position"]
        rgb = SIDE_RGB.get(side_of.get(m["shooter"], ""), (0.3, 0.3, 0.3))
        things.append(fx.entity(
            t_ns, f"missile/{m['id']}", FRAME,
            {"weapon": m["weapon"], "shooter": m["shooter"], "target": m["target"],
             "flight_time_s": m["flight_time_s"]},
            spheres=[{"pose": fx.pose(x, y, z), "size": fx.vector(*(MISSILE_SIZE_M,) * 3),
                      "color": fx.rgba(1.0, 0.6, 0.1)}],
            texts=[fx.text(x, y, z + MISSILE_SIZE_M, m["weapon"], _colour(rgb), 10.0)]))
    return fx.scene_update(t_ns, things), fx.scene_update(t_ns, sensors)


def _arrow(x: float, y: float, z: float, yaw: float, pitch: float, length: float, colour: dict) -> dict:
    return {"pose": fx.pose(x, y, z, yaw, pitch), "shaft_length": 0.6 * length, "shaft_diameter": 0.12 * length,
            "head_length": 0.4 * length, "head_diameter": 0.35 * length, "color": colour}


def _radar_volume(x: float, y: float, z: float, yaw: float, rng: float, half: float, colour: dict) -> dict:
    if half >= math.pi / 2:
        return {"spheres": [{"pose": fx.pose(x, y, z), "size": fx.vector(2 * rng, 2 * rng, 2 * rng),
                             "color": colour}]}
    height, radius = rng * math.cos(half), rng * math.sin(half)
    cx, cy = x + math.cos(yaw) * height / 2, y + math.sin(yaw) * height / 2
    return {"cylinders": [{"pose": fx.along(cx, cy, z, yaw), "size": fx.vector(2 * radius, 2 * radius, height),
                           "bottom_scale": 0.0, "top_scale": 1.0, "color": colour}]}
