"""``import_tlog``: a MAVLink telemetry log (.tlog, as QGroundControl and MAVProxy write) as an mghdata MCAP log.

A tlog is a run of records, each an 8-byte big-endian UNIX time in microseconds and one MAVLink v1 or v2
packet. We frame the records ourselves and let pymavlink decode each packet, CRC included:
``mavutil.mavlink_connection`` parses MAVLink 1 only unless ``MAVLINK20`` is set, and after a damaged packet it
reads whatever follows as a timestamp, so it cannot say how much it dropped. Here every byte that is not part
of a complete, CRC-valid record (a cut-off tail, a packet of another dialect or version of a message) is
skipped, one at a time until the framing is found again, and counted.

The log holds:

- every message on ``/mavlink/<NAME>`` as ``mghdata.mavlink.<NAME>``: pymavlink's fields (char arrays as
  strings, NaN and infinity as null) plus ``sysid`` and ``compid``, with a JSON Schema made from pymavlink's
  definition of the message;
- ``/vehicle/pose`` (``foxglove.PoseInFrame``) at each ATTITUDE of the vehicle once its position is known:
  LOCAL_POSITION_NED or GLOBAL_POSITION_INT (about the first fix, height above home), whichever gives the
  vehicle's position more often (ArduPilot sends the local one only once its EKF has an origin). MAVLink is NED
  with an FRD body; the poses are ENU with an FLU body like every mghdata log (:func:`ned_to_enu`);
- ``/mavlink/events`` (``mghdata.MavlinkEvent``): flight modes and arming from the vehicles' HEARTBEATs, and
  every STATUSTEXT.

Log time is the tlog's own timestamp (the ground station's clock), in nanoseconds.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mghdata import __version__
from mghdata.errors import BadInputError
from mghdata.log.mavlink_events import EVENT_SCHEMA, TOPIC_EVENTS, MavlinkEvents, enum_name, is_vehicle
from mghdata.log.schemas import JSON_SCHEMAS
from mghdata.log.writer import FlightLogWriter
from mghdata.outputs import check_output, staged_output

_STAMP_BYTES = 8
_MAX_TIME_NS = 1 << 64  # MCAP's log time is a uint64 (the year 2554): a later stamp is damage
_EARTH_RADIUS_M = 6_378_137.0
_POSITION_MAX_AGE_NS = 2_000_000_000  # an older position is not the vehicle's any more (a reboot, a lost fix)

@dataclass(frozen=True)
class TlogImport:
    """What one import wrote and what it had to leave out."""

    path: Path
    messages: int
    counts: dict[str, int]
    skipped_bytes: int
    truncated: bool
    """The file ends in bytes that are no complete record (a cut-off download, a recording that was killed)."""
    poses: int
    events: int
    duration_s: float


def ned_to_enu(position: tuple[float, float, float], rpy: tuple[float, float, float]
               ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """North-east-down position and FRD-body roll, pitch, yaw as east-north-up and FLU-body ones.

    The body's x axis stays forward, so roll is unchanged, pitch changes sign (nose up is negative about
    the FLU y axis) and yaw counts counter-clockwise from east instead of clockwise from north.
    """
    (north, east, down), (roll, pitch, yaw) = position, rpy
    return (east, north, -down), (roll, -pitch, math.pi / 2 - yaw)


def import_tlog(path: str | Path, out: str | Path, overwrite: bool = False) -> TlogImport:
    """Write the tlog at ``path`` as an MCAP log at ``out`` (all or nothing)."""
    path, out = Path(path), Path(out)
    check_output(out, overwrite, inputs=[path])  # before the scan, not after it
    records = _Records(_read(path))
    survey = _survey(records, path)
    with staged_output(out, overwrite, inputs=[path]) as staging:
        with FlightLogWriter(staging, survey.recording(path)) as log:
            importer = _Importer(log, survey)
            for t, msg in records:
                importer.add(t, msg)
    return TlogImport(out, sum(survey.counts.values()), dict(sorted(survey.counts.items())), records.skipped,
                      records.truncated, importer.poses, importer.events, (survey.end_ns - survey.start_ns) / 1e9)


def _read(path: Path) -> bytes:
    if not path.exists():
        raise BadInputError("no such file", path)
    if path.is_dir():
        raise BadInputError("is a directory, expected a MAVLink telemetry log (.tlog)", path)
    data = path.read_bytes()
    if not data:
        raise BadInputError("empty file, expected a MAVLink telemetry log (.tlog)", path)
    return data


class _Records:
    """The complete, CRC-valid records of a tlog in file order: (log time in ns, message).

    Each pass counts the bytes between records in ``skipped``.
    """

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.skipped = 0
        self.truncated = False

    def __iter__(self) -> Iterator[tuple[int, mavlink.MAVLink_message]]:
        parser = mavlink.MAVLink(None)
        self.skipped = 0
        i = end = 0
        while i < len(self.data):
            record = self._record(parser, i)
            if record is None:
                self.skipped += 1
                i += 1
                continue
            end = i + _STAMP_BYTES + len(record[1].get_msgbuf())
            yield record
            i = end
        self.truncated = 0 < end < len(self.data)

    def _record(self, parser: mavlink.MAVLink, i: int) -> tuple[int, mavlink.MAVLink_message] | None:
        """The record at ``i``, if a whole one with a valid CRC and a time MCAP can hold starts there."""
        data, start = self.data, i + _STAMP_BYTES
        if start + 3 > len(data) or data[start] not in (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2):
            return None
        if data[start] == mavlink.PROTOCOL_MARKER_V1:
            size = 6 + data[start + 1] + 2
        else:
            signed = data[start + 2] & mavlink.MAVLINK_IFLAG_SIGNED
            size = 10 + data[start + 1] + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
        if start + size > len(data):
            return None
        t_ns = int.from_bytes(data[i:start], "big") * 1000
        if t_ns >= _MAX_TIME_NS:
            return None
        try:
            msg = parser.decode(bytearray(data[start:start + size]))
        except mavlink.MAVError:
            return None
        # An id outside the dialect has no CRC extra to check it by: as likely noise as a message.
        return None if isinstance(msg, mavlink.MAVLink_unknown) else (t_ns, msg)


def _finite(*values: float) -> bool:
    """Whether a pose's numbers are all numbers (a float field of a message may hold NaN or infinity)."""
    return all(math.isfinite(v) for v in values)


def _has_fix(msg: mavlink.MAVLink_global_position_int_message) -> bool:
    return bool(msg.lat or msg.lon)


def _iso(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).isoformat()


@dataclass
class _Survey:
    """What the metadata record must say before the first message is written: a first pass over the records."""

    counts: Counter
    start_ns: int
    end_ns: int
    heartbeat: mavlink.MAVLink_heartbeat_message | None
    fixes: int
    """GLOBAL_POSITION_INTs with a position (ArduPilot sends 0, 0 before its first fix, and indoors)."""
    skipped_bytes: int
    truncated: bool

    @property
    def position_source(self) -> str:
        return "LOCAL_POSITION_NED" if self.counts["LOCAL_POSITION_NED"] >= self.fixes else "GLOBAL_POSITION_INT"

    def recording(self, path: Path) -> dict:
        hb = self.heartbeat
        return {
            "source": "tlog", "input": path.name, "software_version": __version__,
            "vehicle": enum_name("MAV_TYPE", hb.type) if hb else "unknown",
            "autopilot": enum_name("MAV_AUTOPILOT", hb.autopilot) if hb else "unknown",
            "sysid": hb.get_srcSystem() if hb else None,
            "start_time": _iso(self.start_ns), "end_time": _iso(self.end_ns),
            "duration_s": (self.end_ns - self.start_ns) / 1e9,
            "message_counts": dict(sorted(self.counts.items())),
            "skipped_bytes": self.skipped_bytes, "truncated": self.truncated,
            "pose_position_source": self.position_source, "world_frame": "ENU (converted from MAVLink NED)",
        }


def _survey(records: _Records, path: Path) -> _Survey:
    counts: Counter = Counter()
    start = end = None
    heartbeat = None
    fixes = 0
    for t, msg in records:
        name = msg.get_type()
        counts[name] += 1
        start = t if start is None else start
        end = t
        if heartbeat is None and name == "HEARTBEAT" and is_vehicle(msg):
            heartbeat = msg
        fixes += name == "GLOBAL_POSITION_INT" and _has_fix(msg)
    if not counts:
        raise BadInputError(f"no MAVLink messages found in {len(records.data):,} bytes (not a telemetry log?)",
                            path)
    return _Survey(counts, start, end, heartbeat, fixes, records.skipped, records.truncated)


def _jsonable(value: object) -> object:
    """NaN and infinity as null (JSON has neither); arrays element by element."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    return value


_JSON_TYPES = {"char": "string", "float": ["number", "null"], "double": ["number", "null"]}


def _message_schema(msg: mavlink.MAVLink_message) -> str:
    """The name of the message type's JSON Schema, registered on first use from pymavlink's definition."""
    name = f"mghdata.mavlink.{msg.get_type()}"
    if name not in JSON_SCHEMAS:
        lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths))  # array_lengths is in wire order
        properties: dict[str, dict] = {"sysid": {"type": "integer"}, "compid": {"type": "integer"}}
        for field, ftype in zip(msg.fieldnames, msg.fieldtypes):
            prop: dict = {"type": _JSON_TYPES.get(ftype, "integer")}
            if lengths[field] and ftype != "char":
                prop = {"type": "array", "items": prop, "maxItems": lengths[field]}
            if msg.fieldunits_by_name.get(field):
                prop["description"] = msg.fieldunits_by_name[field]
            properties[field] = prop
        JSON_SCHEMAS[name] = {"title": name, "description": f"MAVLink message {msg.get_type()} (id {msg.id}).",
                              "type": "object", "properties": properties, "required": list(properties)}
    return name


class _Importer:
    """Writes each message on its own topic, and the poses and events it implies."""

    def __init__(self, log: FlightLogWriter, survey: _Survey) -> None:
        self.log = log
        self.vehicle = survey.heartbeat.get_srcSystem() if survey.heartbeat else None
        self.position_source = survey.position_source
        self.position: tuple[float, float, float] | None = None  # NED, m
        self.position_ns = 0
        self.origin: tuple[float, float] | None = None  # the first GLOBAL_POSITION_INT fix: lat, lon in rad
        self.event_maker = MavlinkEvents()
        self.poses = self.events = 0

    def add(self, t: int, msg: mavlink.MAVLink_message) -> None:
        name = msg.get_type()
        body = {k: _jsonable(v) for k, v in msg.to_dict().items() if k != "mavpackettype"}
        body.update(sysid=msg.get_srcSystem(), compid=msg.get_srcComponent())
        self.log.write_json(f"/mavlink/{name}", t, body, schema=_message_schema(msg))
        for event in self.event_maker.of(msg):
            self.log.write_json(TOPIC_EVENTS, t, event, schema=EVENT_SCHEMA)
            self.events += 1
        if name not in ("HEARTBEAT", "STATUSTEXT") and self.vehicle in (None, msg.get_srcSystem()):
            if name == self.position_source:
                self._position(t, msg)
            elif (name == "ATTITUDE" and self.position is not None and t - self.position_ns <= _POSITION_MAX_AGE_NS
                  and _finite(msg.roll, msg.pitch, msg.yaw)):
                self.log.write_pose(t, *ned_to_enu(self.position, (msg.roll, msg.pitch, msg.yaw)))
                self.poses += 1

    def _position(self, t: int, msg: mavlink.MAVLink_message) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            if not _finite(msg.x, msg.y, msg.z):  # NaN or infinity: damage, or an estimator that has no fix
                return
            self.position = (msg.x, msg.y, msg.z)
        elif _has_fix(msg):
            lat, lon = math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7)
            self.origin = self.origin or (lat, lon)
            lat0, lon0 = self.origin
            # Equirectangular about the first fix (centimetres over the few kilometres of a flight); height
            # above home, as the AMSL altitude of the first fixes can be hundreds of metres off.
            self.position = ((lat - lat0) * _EARTH_RADIUS_M, (lon - lon0) * _EARTH_RADIUS_M * math.cos(lat0),
                             -msg.relative_alt * 1e-3)
        else:
            return
        self.position_ns = t
