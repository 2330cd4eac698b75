"""Foxglove views of a log: ``foxglove.SceneUpdate`` messages for the 3D panel, and the shipped panel layouts.

Scenes are JSON messages whose schema is Foxglove's own JSON Schema of ``foxglove.SceneUpdate`` (copied into
``foxglove_schemas/``, see its README), so Foxglove's 3D panel reads them as it reads its protobuf ones. Each
message is the whole scene at one step: it deletes every entity shown before (``ALL``) and draws the entities
of that step, so seeking anywhere in a log shows exactly that step. Units are those of the log: metres, ENU.

Layouts (``layouts/<kind>.json``) are Foxglove's exported-layout format (``configById``, ``layout`` tree,
``globalVariables``, ``userNodes``, ``playbackConfig``): ``mghdata foxglove-layout --kind KIND -o layout.json``
writes one; Foxglove imports it from *Layouts > Import from file*.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from functools import cache
from importlib import resources
from pathlib import Path

from mghdata.errors import BadArgumentError

LAYOUT_KINDS = ("flight", "tactical", "coverage")
"""Kinds of log with a shipped layout: quadcopter flights (``record --source sim|tello|mavlink``), tactical
engagements (``--source tactical``) and coverage episodes (``--source coverage``)."""

Colour = tuple[float, float, float, float]

DELETE_ALL = 1
"""``foxglove.SceneEntityDeletionType.ALL``."""
LINE_LIST = 2
"""``foxglove.LineType.LINE_LIST``: segments 0-1, 2-3, ..."""


def json_schema(name: str = "SceneUpdate") -> dict:
    """Foxglove's JSON Schema of ``foxglove.<name>`` as shipped in ``foxglove_schemas/``."""
    return _schema_text(name)


@cache
def _schema_text(name: str) -> dict:
    return json.loads(resources.files("mghdata.log").joinpath("foxglove_schemas", f"{name}.json").read_text())


def stamp(ns: int) -> dict:
    """A Foxglove ``time`` from integer nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def rgba(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": round(r, 3), "g": round(g, 3), "b": round(b, 3), "a": round(a, 3)}


def pose(x: float, y: float, z: float, yaw: float = 0.0, pitch: float = 0.0) -> dict:
    """A ``foxglove.Pose`` at (x, y, z) turned ``yaw`` about +z (ENU yaw: 0 = east, counter-clockwise) and then
    ``pitch`` nose-up; the primitive's +x axis points that way."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(-pitch / 2), math.sin(-pitch / 2)   # nose up is a negative turn about +y in FLU
    q = {"x": -sy * sp, "y": cy * sp, "z": sy * cp, "w": cy * cp}
    return {"position": {"x": round(x, 2), "y": round(y, 2), "z": round(z, 2)},
            "orientation": {k: round(v, 6) for k, v in q.items()}}


def along(x: float, y: float, z: float, yaw: float) -> dict:
    """A pose whose +z axis points horizontally along ``yaw`` (a cylinder's axis: a cone that opens that way)."""
    return pose(x, y, z, yaw, -math.pi / 2)


def vector(x: float, y: float, z: float) -> dict:
    return {"x": round(x, 2), "y": round(y, 2), "z": round(z, 2)}


def entity(t_ns: int, entity_id: str, frame_id: str, metadata: dict | None = None, **primitives: list) -> dict:
    """A ``foxglove.SceneEntity`` with every field the schema asks for (``arrows=[...]``, ``cubes=[...]``, ...)."""
    body = {"timestamp": stamp(t_ns), "frame_id": frame_id, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()]}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        body[kind] = primitives.pop(kind, [])
    if primitives:
        raise TypeError(f"not a SceneEntity primitive: {', '.join(primitives)}")
    return body


def scene_update(t_ns: int, entities: Sequence[dict]) -> dict:
    """The whole scene at ``t_ns``: everything drawn before goes, ``entities`` come."""
    return {"deletions": [{"timestamp": stamp(t_ns), "type": DELETE_ALL, "id": ""}], "entities": list(entities)}


def text(x: float, y: float, z: float, label: str, colour: dict, size: float = 13.0) -> dict:
    """A label that faces the camera and keeps its size on screen (pixels) at any zoom."""
    return {"pose": pose(x, y, z), "billboard": True, "font_size": size, "scale_invariant": True, "color": colour,
            "text": label}


def segments(points: Sequence[tuple[float, float, float]], colour: dict, thickness: float = 1.5) -> dict:
    """Line segments (pairs of points), ``thickness`` in pixels."""
    return {"type": LINE_LIST, "pose": pose(0, 0, 0), "thickness": thickness, "scale_invariant": True,
            "points": [vector(*p) for p in points], "color": colour, "colors": [], "indices": []}


# --- layouts ------------------------------------------------------------------------------------------------

def layout(kind: str) -> dict:
    """The shipped Foxglove layout for ``kind`` (one of :data:`LAYOUT_KINDS`)."""
    if kind not in LAYOUT_KINDS:
        raise BadArgumentError(f"--kind {kind!r}: layouts are {', '.join(LAYOUT_KINDS)}")
    return json.loads(resources.files("mghdata.log").joinpath("layouts", f"{kind}.json").read_text())


def write_layout(kind: str, output: str | Path, overwrite: bool = False) -> Path:
    """Write the layout for ``kind`` to ``output`` (refused if it exists, unless ``overwrite``)."""
    from mghdata.outputs import staged_output

    data = layout(kind)
    with staged_output(output, overwrite) as staging:
        staging.write_text(json.dumps(data, indent=2) + "\n")
    return Path(output)


def layout_topics(data: dict) -> dict[str, set[str]]:
    """Every topic a layout names, by panel id: 3D panels' ``topics``, Image panels' ``imageMode.imageTopic``,
    Plot ``paths`` and Raw Messages ``topicPath`` (a message path's topic is what precedes ``.``, ``{`` or ``[``)."""
    out: dict[str, set[str]] = {}
    for panel, config in data["configById"].items():
        names: set[str] = set(config.get("topics", {}))
        if config.get("imageMode", {}).get("imageTopic"):
            names.add(config["imageMode"]["imageTopic"])
        names |= {_path_topic(p["value"]) for p in config.get("paths", ())}
        if config.get("topicPath"):
            names.add(_path_topic(config["topicPath"]))
        out[panel] = names
    return out


def layout_panels(tree: dict | str) -> Iterator[str]:
    """The panel ids a layout tree places (its leaves)."""
    if isinstance(tree, str):
        yield tree
        return
    yield from layout_panels(tree["first"])
    yield from layout_panels(tree["second"])


def _path_topic(path: str) -> str:
    end = min((i for i in (path.find(c) for c in ".{[") if i > 0), default=len(path))
    return path[:end]
