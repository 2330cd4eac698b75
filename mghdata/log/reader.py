"""``FlightLogReader``: read any MCAP file linearly, ours or anyone's.

Linear reading (the ``mcap`` package's ``StreamReader``) works on every variant of
the conformance suite, including those whose summary lacks channels (where the
seeking reader raises ``KeyError``), and it tells a truncated file from a whole
one. Damage becomes a :class:`~mghdata.errors.BadInputError` naming the file,
unless ``salvage=True`` (used by ``dataset recover``), which stops quietly at the
first damaged record and sets :attr:`FlightLogReader.truncated`.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from mghdata.errors import BadInputError
from mghdata.log.schemas import RECORDING_METADATA

MCAP_MAGIC = b"\x89MCAP0\r\n"
_KNOWN_MAGIC = {b"\x89PNG": "a PNG image", b"\xff\xd8\xff": "a JPEG image", b"PAR1": "a Parquet file",
                b"{": "a JSON file", b"PK": "a zip archive"}
# Errors the mcap package and the decompressors raise on damaged data.
_DAMAGE = (McapError, EOFError, ValueError, KeyError, zlib.error, OSError, RuntimeError)


@dataclass(frozen=True)
class LogMessage:
    topic: str
    log_time_ns: int
    schema_name: str
    encoding: str
    data: bytes

    def json(self) -> dict:
        return json.loads(self.data)

    def image_bytes(self) -> bytes:
        """The encoded image (JPEG or PNG) of a ``foxglove.CompressedImage``."""
        msg = CompressedImage()
        msg.ParseFromString(self.data)
        return msg.data

    def image(self) -> np.ndarray:
        """Decode a ``foxglove.CompressedImage`` to RGB pixels."""
        return decode_image(self.image_bytes())


def decode_image(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("undecodable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def check_mcap_file(path: str | Path) -> Path:
    """Raise a one-line error unless ``path`` is an existing file that starts like an MCAP."""
    path = Path(path)
    if not path.exists():
        raise BadInputError("no such file", path)
    if path.is_dir():
        raise BadInputError("is a directory, expected an MCAP file", path)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        kind = next((name for magic, name in _KNOWN_MAGIC.items() if head.startswith(magic)), None)
        what = "an empty file" if not head else kind or "unrecognised data"
        raise BadInputError(f"not an MCAP file ({what})", path)
    return path


class FlightLogReader:
    """Streams the messages of one MCAP file; collects schemas, channels and metadata on the way."""

    def __init__(self, path: str | Path, salvage: bool = False) -> None:
        self.path = check_mcap_file(path)
        self.salvage = salvage
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        self.records_read = 0

    def records(self) -> Iterator[Schema | Channel | Message | Metadata]:
        """Every schema, channel, message and metadata record, in file order."""
        self.truncated = False
        with open(self.path, "rb") as f:
            reader = StreamReader(f, validate_crcs=True)
            try:
                for record in reader.records:
                    if isinstance(record, Footer):
                        break
                    if isinstance(record, Schema):
                        self.schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self.channels[record.id] = record
                    elif isinstance(record, Metadata):
                        self.metadata[record.name] = dict(record.metadata)
                    elif not isinstance(record, Message):
                        continue
                    self.records_read += 1
                    yield record
            except _DAMAGE as exc:
                self.truncated = True
                if not self.salvage:
                    raise BadInputError(
                        f"truncated or corrupt after {self.records_read} records ({exc.__class__.__name__}); "
                        "`mghdata dataset recover` salvages the complete chunks", self.path) from None

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        wanted = None if topics is None else set(topics)
        for record in self.records():
            if not isinstance(record, Message):
                continue
            channel = self.channels.get(record.channel_id)
            if channel is None:
                if self.salvage:
                    continue
                raise BadInputError(f"message on unknown channel {record.channel_id}", self.path)
            if wanted is not None and channel.topic not in wanted:
                continue
            schema = self.schemas.get(channel.schema_id)
            yield LogMessage(channel.topic, record.log_time, schema.name if schema else "",
                             channel.message_encoding, record.data)

    def recording(self) -> dict:
        """The ``mghdata.recording`` metadata, values JSON-decoded where they are JSON."""
        if RECORDING_METADATA not in self.metadata:
            for record in self.records():
                if isinstance(record, Message) or RECORDING_METADATA in self.metadata:
                    break
        raw = self.metadata.get(RECORDING_METADATA, {})
        out = {}
        for key, value in raw.items():
            try:
                out[key] = json.loads(value)
            except ValueError:
                out[key] = value
        return out
