"""Topics and message schemas of an mghdata flight log (see DESIGN.md, "The log format").

Camera frames and poses use Foxglove's protobuf schemas so Foxglove shows them as
they are; everything else is a JSON message named ``mghdata.<Name>`` whose schema
is a JSON Schema, so any MCAP tool can read it and Foxglove plots its numbers.
"""

from __future__ import annotations

TOPIC_CAMERA = "/camera/image"
TOPIC_POSE = "/vehicle/pose"
TOPIC_STATE = "/vehicle/state"
TOPIC_ACTION = "/pilot/action"
TOPIC_DETECTION = "/target/detection"
TOPIC_EPISODE = "/episode"
TOPIC_COVERAGE = "/coverage/state"
TOPIC_COVERAGE_IMAGE = "/coverage/image"

RECORDING_METADATA = "mghdata.recording"
WORLD_FRAME = "room"

_vec = {"type": "array", "items": {"type": "number"}}
# Every per-tick message says which episode and control step it belongs to.
_tick = {"episode": {"type": "integer"}, "step": {"type": "integer"}}
_named_values = {"names": {"type": "array", "items": {"type": "string"}}, "values": _vec}

JSON_SCHEMAS: dict[str, dict] = {
    "mghdata.VehicleState": {
        "title": "mghdata.VehicleState",
        "description": "Telemetry at a control tick. SI units, body frame FLU, world frame ENU.",
        "type": "object",
        "properties": {
            **_tick,
            "velocity": {**_vec, "description": "IMU body-frame velocity, m/s"},
            "acceleration": {**_vec, "description": "IMU body-frame acceleration, m/s^2"},
            "position": {**_vec, "description": "world position, m (where known)"},
            "attitude": {**_vec, "description": "roll, pitch, yaw in rad (where known)"},
            "collided": {"type": "boolean"},
            "extras": {"type": "object"},
        },
        "required": ["episode", "step", "velocity", "acceleration"],
    },
    "mghdata.Action": {
        "title": "mghdata.Action",
        "description": "A pilot command, normalised to [-1, 1] (Tello rc semantics).",
        "type": "object",
        "properties": {**_tick, **_named_values},
        "required": ["episode", "step", "names", "values"],
    },
    "mghdata.TargetDetection": {
        "title": "mghdata.TargetDetection",
        "description": "Target label of the frame seen at a control tick; reward is the sparse success reward.",
        "type": "object",
        "properties": {
            **_tick,
            "visible": {"type": "boolean"},
            "center": _vec,
            "size": {"type": "number"},
            "success": {"type": "boolean"},
            "reward": {"type": "number"},
            "detector": {"type": "string"},
        },
        "required": ["episode", "step", "visible", "center", "size", "success", "reward"],
    },
    "mghdata.Episode": {
        "title": "mghdata.Episode",
        "description": "Episode start or end; an end carries its outcome.",
        "type": "object",
        "properties": {
            "episode": {"type": "integer"},
            "event": {"enum": ["start", "end"]},
            "outcome": {"enum": ["success", "collision", "timeout", "interrupted"]},
            "steps": {"type": "integer"},
            "seed": {"type": ["integer", "null"]},
        },
        "required": ["episode", "event"],
    },
    "mghdata.CoverageState": {
        "title": "mghdata.CoverageState",
        "description": "UAV base stations and their users after a step of the coverage env (cells and metres).",
        "type": "object",
        "properties": {
            **_tick,
            "uav_cells": {"type": "array", "items": _vec, "description": "UAV grid cells (x, y)"},
            "user_cells": {"type": "array", "items": _vec, "description": "user positions in cells (x, y)"},
            "cell_size_m": {"type": "number"},
            "sinr_db": {**_vec, "description": "every user's downlink SINR, dB"},
            "mean_sinr_db": {"type": "number"},
            "outages": {"type": "integer", "description": "users at or below the outage SINR"},
            "reward": {"type": "number"},
        },
        "required": ["episode", "step", "uav_cells", "user_cells", "sinr_db", "mean_sinr_db", "outages"],
    },
    "mghdata.Vector": {
        "title": "mghdata.Vector",
        "description": "A named numeric vector: a LeRobot feature with no mghdata topic of its own.",
        "type": "object",
        "properties": {**_tick, **_named_values},
        "required": ["values"],
    },
}

TOPIC_SCHEMAS = {
    TOPIC_STATE: "mghdata.VehicleState",
    TOPIC_ACTION: "mghdata.Action",
    TOPIC_DETECTION: "mghdata.TargetDetection",
    TOPIC_EPISODE: "mghdata.Episode",
    TOPIC_COVERAGE: "mghdata.CoverageState",
}
