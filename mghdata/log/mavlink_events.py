"""``/mavlink/events``: what a MAVLink vehicle says happened, the same for an imported tlog and a live recording.

A vehicle's flight mode (its first HEARTBEAT and each change), arming and disarming come from its HEARTBEATs;
every STATUSTEXT is an event too, since that is where an autopilot says why it refuses to arm
("PreArm: Need Position Estimate").
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mghdata.log.schemas import JSON_SCHEMAS

TOPIC_EVENTS = "/mavlink/events"
EVENT_SCHEMA = "mghdata.MavlinkEvent"
ARMING_PREFIXES = ("PreArm:", "Arm:")
"""How ArduPilot starts the STATUSTEXT lines that say why it will not arm (PX4 says "Preflight Fail: ...")."""

# The writer takes JSON schemas from this registry.
JSON_SCHEMAS[EVENT_SCHEMA] = {
    "title": EVENT_SCHEMA,
    "description": "Something a MAVLink vehicle says happened: its flight mode (its first HEARTBEAT and each "
                   "change), arming, disarming, or a STATUSTEXT.",
    "type": "object",
    "properties": {
        "type": {"enum": ["mode", "arm", "disarm", "statustext"]},
        "sysid": {"type": "integer"},
        "compid": {"type": "integer"},
        "mode": {"type": "string", "description": "mode, arm, disarm: the flight mode (mavutil.mode_string_v10)"},
        "previous_mode": {"type": ["string", "null"], "description": "mode: null at the vehicle's first HEARTBEAT"},
        "armed": {"type": "boolean"},
        "severity": {"type": "integer", "description": "statustext: MAV_SEVERITY, 0 emergency .. 7 debug"},
        "severity_name": {"type": "string"},
        "text": {"type": "string"},
    },
    "required": ["type", "sysid", "compid"],
}


def is_vehicle(heartbeat: mavlink.MAVLink_heartbeat_message) -> bool:
    """A flight controller, not a ground station, gimbal or companion computer."""
    return heartbeat.type != mavlink.MAV_TYPE_GCS and heartbeat.autopilot != mavlink.MAV_AUTOPILOT_INVALID


def enum_name(enum: str, value: int) -> str:
    """``MAV_SEVERITY`` 2 -> ``critical``: a MAVLink enum value by its name, or the number where unknown."""
    entry = mavlink.enums[enum].get(value)
    return entry.name.removeprefix(f"{enum}_").lower() if entry else str(value)


def is_arming_reason(text: str) -> bool:
    return text.startswith(ARMING_PREFIXES) or text.startswith("Preflight Fail")


class MavlinkEvents:
    """Turns messages into ``mghdata.MavlinkEvent`` dicts, remembering each vehicle's last mode and arming."""

    def __init__(self) -> None:
        self._modes: dict[tuple[int, int], tuple[str, bool]] = {}

    def of(self, msg: mavlink.MAVLink_message) -> list[dict]:
        """The events this message makes (none for most)."""
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            return [self._event(msg, "statustext", severity=msg.severity,
                                severity_name=enum_name("MAV_SEVERITY", msg.severity), text=msg.text)]
        if kind != "HEARTBEAT" or not is_vehicle(msg):
            return []
        mode, armed = mavutil.mode_string_v10(msg), bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        previous = self._modes.get(source)
        self._modes[source] = (mode, armed)
        events = []
        if previous is None or previous[0] != mode:
            events.append(self._event(msg, "mode", mode=mode, previous_mode=previous and previous[0], armed=armed))
        if previous is not None and previous[1] != armed:
            events.append(self._event(msg, "arm" if armed else "disarm", mode=mode, armed=armed))
        return events

    @staticmethod
    def _event(msg: mavlink.MAVLink_message, kind: str, **fields: object) -> dict:
        return {"type": kind, "sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent(), **fields}

