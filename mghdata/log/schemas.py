"""Topics and message schemas of an mghdata flight log (see DESIGN.md, "The log format").

Camera frames and poses use Foxglove's protobuf schemas so Foxglove shows them as
they are; everything else is a JSON message named ``mghdata.<Name>`` whose schema
is a JSON Schema, so any MCAP tool can read it and Foxglove plots its numbers. The 3-D scenes
(``/scene``, ``/scene/sensors``) are JSON ``foxglove.SceneUpdate`` messages under Foxglove's own JSON Schema
(:mod:`mghdata.log.foxglove`).
"""

from __future__ import annotations

from mghdata.log.foxglove import json_schema as _foxglove_json_schema

TOPIC_CAMERA = "/camera/image"
TOPIC_VIDEO = "/camera/video"
"""The camera's H.264 as received, one access unit per message (where the vehicle streams it)."""
TOPIC_POSE = "/vehicle/pose"
TOPIC_STATE = "/vehicle/state"
TOPIC_ACTION = "/pilot/action"
TOPIC_DETECTION = "/target/detection"
TOPIC_EPISODE = "/episode"
TOPIC_SAFETY_EVENTS = "/safety/events"
TOPIC_COVERAGE = "/coverage/state"
TOPIC_COVERAGE_IMAGE = "/coverage/image"
TOPIC_TACTICAL_ENTITIES = "/tactical/entities"
TOPIC_TACTICAL_OBSERVATION = "/tactical/observation"
TOPIC_TACTICAL_REWARD = "/tactical/reward"
TOPIC_TACTICAL_EVENTS = "/tactical/events"
TOPIC_TACTICAL_IMAGE = "/tactical/image"
TOPIC_SCENE = "/scene"
"""Tactical and coverage logs: the entities as Foxglove 3D-panel primitives, one whole scene per step."""
TOPIC_SCENE_SENSORS = "/scene/sensors"
"""Tactical logs: radar volumes (translucent cones and spheres), apart so the 3D panel can hide them."""
SCENE_SCHEMA = "foxglove.SceneUpdate"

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
            "outcome": {"enum": ["success", "collision", "timeout", "interrupted", "safety", "link_lost",
                                 "vehicle_error", "win", "draw", "loss"],
                        "description": "quadcopter: success, collision, safety (the safety guard landed it, see "
                                       "/safety/events), link_lost (the vehicle fell silent) or "
                                       "vehicle_error (it failed otherwise; both end the recording); "
                                       "tactical: win, draw, loss (paper 001 §5.2); any: timeout (horizon), "
                                       "interrupted (Ctrl-C)"},
            "steps": {"type": "integer"},
            "seed": {"type": ["integer", "null"]},
            "scenario": {"type": "string", "description": "tactical: the scenario's name"},
            "agents": {"type": "array", "items": {"type": "string"}},
            "returns": {"type": "object", "description": "tactical: each agent's summed reward",
                        "additionalProperties": {"type": "number"}},
            "enemies_destroyed": {"type": "integer"},
            "agents_destroyed": {"type": "integer"},
        },
        "required": ["episode", "event"],
    },
    "mghdata.SafetyEvent": {
        "title": "mghdata.SafetyEvent",
        "description": "A safety guard trigger: geofence, battery or emergency_land (the vehicle landed), watchdog "
                       "(no fresh command: hover), or a limit that started acting (action_limit, speed_limit, "
                       "rate_limit); from the recorder, link_lost or vehicle_error (the vehicle fell silent or "
                       "failed; detail.error says how, and the recording ends). The episode and step are those of "
                       "the observation it came with.",
        "type": "object",
        "properties": {
            **_tick,
            "event": {"enum": ["geofence", "watchdog", "battery", "emergency_land", "action_limit", "speed_limit",
                               "rate_limit", "link_lost", "vehicle_error"]},
            "detail": {"type": "object", "description": "what tripped it (SI units) and the response: hover, land "
                                                        "or limit"},
        },
        "required": ["event", "detail"],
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
            "new_outages": {"type": "integer", "description": "users who entered outage this step"},
            "reward": {"type": "number"},
        },
        "required": ["episode", "step", "uav_cells", "user_cells", "sinr_db", "mean_sinr_db", "outages"],
    },
    "mghdata.TacticalEntities": {
        "title": "mghdata.TacticalEntities",
        "description": "Every entity of a tactical scenario and the missiles in flight, at a step (true state). "
                       "ENU metres; heading and turret as ENU yaw in rad (0 = east, counter-clockwise).",
        "type": "object",
        "properties": {
            **_tick,
            "time_s": {"type": "number"},
            "entities": {"type": "array", "items": {"type": "object", "properties": {
                "name": {"type": "string"},
                "side": {"enum": ["blue", "red"]},
                "type": {"type": "string", "description": "platform, e.g. F-16, MiG-29, ZSU-23-4"},
                "kind": {"enum": ["air", "ground"]},
                "intelligent": {"type": "boolean", "description": "an agent (the learner flies it)"},
                "position": {**_vec, "description": "x east, y north, altitude, m"},
                "heading": {"type": "number"},
                "speed": {"type": "number", "description": "m/s"},
                "turret": {"type": "number", "description": "ground units: turret yaw, rad"},
                "damage": {"type": "integer", "description": "0-3; 3 destroys"},
                "alive": {"type": "boolean"},
                "radar_on": {"type": "boolean"},
                "jammer_on": {"type": "boolean"},
                "chaff_left": {"type": "integer"},
                "rounds": {"type": "array", "items": {"type": "integer"}, "description": "radar, IR weapon"},
            }, "required": ["name", "side", "type", "position", "heading", "speed", "damage", "alive"]}},
            "missiles": {"type": "array", "items": {"type": "object", "properties": {
                "id": {"type": "integer"}, "shooter": {"type": "string"}, "target": {"type": "string"},
                "weapon": {"type": "string"}, "position": _vec, "flight_time_s": {"type": "number"}}}},
        },
        "required": ["episode", "step", "entities"],
    },
    "mghdata.TacticalObservation": {
        "title": "mghdata.TacticalObservation",
        "description": "What one agent observes at a step (its own sensors and datalink; names in the recording's "
                       "observation_names) and the mask of its valid tactical actions (groups layout, flat; names "
                       "in mask_names).",
        "type": "object",
        "properties": {**_tick, "agent": {"type": "string"}, "values": _vec,
                       "action_mask": {"type": "array", "items": {"enum": [0, 1]}}},
        "required": ["episode", "step", "agent", "values", "action_mask"],
    },
    "mghdata.TacticalAction": {
        "title": "mghdata.TacticalAction",
        "description": "One agent's hybrid action at a step: a continuous manoeuvre in [-1, 1] and one id per "
                       "tactical group (self, fire, message; 0 = nothing from that group).",
        "type": "object",
        "properties": {
            **_tick,
            "agent": {"type": "string"},
            "manoeuvre": {**_vec, "description": "speed, heading and altitude rates as fractions of the limits"},
            "manoeuvre_names": {"type": "array", "items": {"type": "string"}},
            "tactical": {"type": "array", "items": {"type": "integer"}, "description": "self, fire, message ids"},
            "tactical_names": {"type": "array", "items": {"type": "string"}},
        },
        "required": ["episode", "step", "agent", "manoeuvre", "tactical"],
    },
    "mghdata.TacticalReward": {
        "title": "mghdata.TacticalReward",
        "description": "One agent's reward for the step that led to this one (paper 001 §5.3): own hit + enemy hit.",
        "type": "object",
        "properties": {**_tick, "agent": {"type": "string"}, "reward": {"type": "number"},
                       "own_hit": {"type": "number"}, "enemy_hit": {"type": "number"}},
        "required": ["episode", "step", "agent", "reward"],
    },
    "mghdata.TacticalEvent": {
        "title": "mghdata.TacticalEvent",
        "description": "Something that happened in the step that led to this one: a missile launch, a gun burst, a "
                       "hit (damage = the target's level after it), a miss (reason: miss, chaff, jammer, lost_lock) "
                       "or a kill.",
        "type": "object",
        "properties": {
            **_tick,
            "time_s": {"type": "number"},
            "type": {"enum": ["launch", "burst", "hit", "miss", "kill"]},
            "shooter": {"type": ["string", "null"]},
            "target": {"type": "string"},
            "weapon": {"type": ["string", "null"]},
            "range_m": {"type": "number"},
            "damage": {"type": "integer"},
            "reason": {"type": "string"},
        },
        "required": ["episode", "step", "type", "target"],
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
    TOPIC_SAFETY_EVENTS: "mghdata.SafetyEvent",
    TOPIC_COVERAGE: "mghdata.CoverageState",
    TOPIC_TACTICAL_ENTITIES: "mghdata.TacticalEntities",
    TOPIC_TACTICAL_OBSERVATION: "mghdata.TacticalObservation",
    TOPIC_TACTICAL_REWARD: "mghdata.TacticalReward",
    TOPIC_TACTICAL_EVENTS: "mghdata.TacticalEvent",
    TOPIC_SCENE: SCENE_SCHEMA,
    TOPIC_SCENE_SENSORS: SCENE_SCHEMA,
}
"""The default schema of each JSON topic; ``/pilot/action`` of a tactical log is ``mghdata.TacticalAction``."""

JSON_SCHEMAS[SCENE_SCHEMA] = _foxglove_json_schema("SceneUpdate")
