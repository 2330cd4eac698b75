"""``FlightLogReader``: read any MCAP file linearly, ours or anyone's, and say exactly where it is damaged.

Linear reading works on every variant of the conformance suite, including those whose summary lacks
channels (where the ``mcap`` package's seeking reader raises ``KeyError``). The records are framed here,
each body read whole and bounded by what the file holds, then parsed by the ``mcap`` package's record
classes; chunks are decompressed no further than their declared size and checked against their CRC, and
the data section against the one in ``DataEnd``. So a hostile length cannot allocate more than the file,
and every truncation or corruption is one :class:`~mghdata.errors.BadInputError` naming the file and the
byte where reading stopped.

With ``salvage=True`` (``dataset recover``) the reader keeps whatever is whole instead: every complete
chunk, the complete records at the start of a chunk cut short, and it skips a chunk whose contents fail
their CRC. :attr:`FlightLogReader.truncated` then says whether anything was left behind.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema

from mghdata.errors import BadInputError, first_line
from mghdata.log.schemas import RECORDING_METADATA

MCAP_MAGIC = b"\x89MCAP0\r\n"
_KNOWN_MAGIC = {b"\x89PNG": "a PNG image", b"\xff\xd8\xff": "a JPEG image", b"PAR1": "a Parquet file",
                b"{": "a JSON file", b"PK": "a zip archive"}
_RECORD_HEAD = struct.Struct("<BQ")
_PARSED = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata, Opcode.CHUNK: Chunk,
           Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer}
"""The top-level records the reader needs; the rest (header, indexes, statistics, attachments) are skipped."""
_IN_CHUNK = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)
_TOP_LEVEL = (*_IN_CHUNK, Opcode.METADATA)
"""What the reader yields, from chunks and from outside them."""

Record = Schema | Channel | Message | Metadata


class _Damage(Exception):
    """Where and why reading stopped; becomes a :class:`BadInputError` (or the end of a salvage)."""

    def __init__(self, offset: int, problem: str) -> None:
        super().__init__(problem)
        self.offset = offset
        self.problem = problem


@dataclass(frozen=True)
class LogMessage:
    topic: str
    log_time_ns: int
    schema_name: str
    encoding: str
    data: bytes
    source: Path | None = field(default=None, compare=False, repr=False)
    """The file it came from, named by the errors of the decoders below."""

    def _bad(self, what: str, exc: BaseException) -> BadInputError:
        return BadInputError(f"{self.topic} message at {self.log_time_ns} ns is not {what} ({first_line(exc)})",
                             self.source)

    def json(self) -> dict:
        """The JSON body; a message that is not a JSON object is one :class:`BadInputError`."""
        try:
            body = json.loads(self.data)
        except ValueError as exc:
            raise self._bad("JSON", exc) from None
        if not isinstance(body, dict):
            raise self._bad("a JSON object", TypeError(type(body).__name__))
        return body

    def image_bytes(self) -> bytes:
        """The encoded image (JPEG or PNG) of a ``foxglove.CompressedImage``."""
        msg = CompressedImage()
        try:
            msg.ParseFromString(self.data)
        except DecodeError as exc:
            raise self._bad("a foxglove.CompressedImage", exc) from None
        return msg.data

    def image(self) -> np.ndarray:
        """Decode a ``foxglove.CompressedImage`` to RGB pixels."""
        return decode_image(self.image_bytes())


def decode_image(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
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
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BadInputError(f"cannot be read ({exc.strerror or first_line(exc)})", path) from None
    if head != MCAP_MAGIC:
        kind = next((name for magic, name in _KNOWN_MAGIC.items() if head.startswith(magic)), None)
        what = "an empty file" if not head else kind or "unrecognised data"
        raise BadInputError(f"not an MCAP file ({what})", path)
    return path


def _name(opcode: int) -> str:
    return Opcode(opcode).name.lower() if opcode in Opcode._value2member_map_ else f"unknown (0x{opcode:02x})"


def _parse(opcode: int, body: bytes, offset: int) -> object:
    """One record's body through the ``mcap`` package's record class; damage becomes :class:`_Damage`."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, len(body))
        return _PARSED[opcode].read(stream)
    except (McapError, struct.error, ValueError) as exc:  # short fields, bad lengths, strings not UTF-8
        raise _Damage(offset, f"a damaged {_name(opcode)} record ({first_line(exc)})") from None


def _decompress(chunk: Chunk, offset: int, partial: bool = False) -> bytes:
    """A chunk's records, never more than its declared size; ``partial``: the start of a chunk cut short."""
    limit = chunk.uncompressed_size
    if chunk.compression not in ("", "zstd", "lz4"):
        raise _Damage(offset, f"a chunk of unknown compression {chunk.compression[:20]!r}")
    try:
        if chunk.compression == "":
            data = chunk.data[: limit + 1]
        elif chunk.compression == "zstd":
            import zstandard

            data = _bounded(zstandard.ZstdDecompressor().stream_reader(chunk.data).read, limit + 1)
        else:
            import lz4.frame

            lz4_reader = lz4.frame.LZ4FrameDecompressor()
            data = lz4_reader.decompress(chunk.data, max_length=min(1 << 20, limit + 1))
            data += _bounded(lambda n: b"" if lz4_reader.eof else lz4_reader.decompress(b"", max_length=n),
                             limit + 1 - len(data))
    except Exception as exc:  # noqa: BLE001 - zstandard.ZstdError, lz4's RuntimeError: the chunk is damaged
        if partial:
            return b""
        raise _Damage(offset, f"a chunk that does not decompress ({first_line(exc)})") from None
    if partial:
        return data[:limit]
    if len(data) != limit:
        size = f"{len(data):,}" if len(data) < limit else "more than"
        raise _Damage(offset, f"a chunk that decompresses to {size} bytes where its header says {limit:,}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _Damage(offset, "a chunk that fails its CRC")
    return data


def _bounded(read: Callable[[int], bytes], limit: int) -> bytes:
    """Up to ``limit`` bytes from ``read(n)``, a megabyte at a time: a damaged size allocates nothing up front."""
    parts, size = [], 0
    while size < limit and (part := read(min(1 << 20, limit - size))):
        parts.append(part)
        size += len(part)
    return b"".join(parts)


def _chunk_records(data: bytes, offset: int, partial: bool = False) -> list[Record]:
    """The schemas, channels and messages in a chunk's decompressed bytes (``partial``: the complete ones)."""
    records: list[Record] = []
    at = 0
    while len(data) - at >= _RECORD_HEAD.size:
        opcode, length = _RECORD_HEAD.unpack_from(data, at)
        body = data[at + _RECORD_HEAD.size: at + _RECORD_HEAD.size + length]
        if len(body) < length:
            break
        if opcode in _IN_CHUNK:
            try:
                records.append(_parse(opcode, body, offset))
            except _Damage:
                if partial:
                    break
                raise
        at += _RECORD_HEAD.size + length
    if at < len(data) and not partial:
        raise _Damage(offset, "a chunk whose last record is cut short")
    return records


class FlightLogReader:
    """Streams the messages of one MCAP file; collects schemas, channels and metadata on the way."""

    def __init__(self, path: str | Path, salvage: bool = False) -> None:
        self.path = check_mcap_file(path)
        self.salvage = salvage
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        """Salvage only: reading stopped at damage, or skipped a damaged chunk."""
        self.problems: list[str] = []
        """Salvage only: where and why, as :class:`BadInputError` would have said it, in file order."""
        self.records_read = 0

    @property
    def problem(self) -> str | None:
        """:attr:`problems` in a line (the first three)."""
        more = f"; and {len(self.problems) - 3} more" if len(self.problems) > 3 else ""
        return "; ".join(self.problems[:3]) + more if self.problems else None

    def records(self) -> Iterator[Record]:
        """Every schema, channel, message and metadata record of the data section, in file order."""
        self.truncated, self.problems, self.records_read = False, [], 0
        with open(self.path, "rb") as f:
            try:
                for record in self._data_section(f):
                    if isinstance(record, Schema):
                        self.schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self.channels[record.id] = record
                    elif isinstance(record, Metadata):
                        self.metadata[record.name] = dict(record.metadata)
                    self.records_read += 1
                    yield record
            except _Damage as damage:
                self._damaged(damage)

    def _damaged(self, damage: _Damage) -> None:
        problem = f"truncated or corrupt at byte {damage.offset:,}: {damage.problem}, after {self.records_read} records"
        if not self.salvage:
            raise BadInputError(f"{problem}; `mghdata dataset recover` salvages the complete chunks",
                                self.path) from None
        self._note(problem)

    def _note(self, problem: str) -> None:
        """Salvage: what was left behind."""
        self.truncated = True
        self.problems.append(problem)

    def _data_section(self, f: BinaryIO) -> Iterator[Record]:
        """Frame every record; yield the data section's; check the CRCs and that the file ends in a footer."""
        size = os.fstat(f.fileno()).st_size
        data_crc = zlib.crc32(f.read(len(MCAP_MAGIC)))
        summary_crc: int | None = None  # from the first record after the data end
        while True:
            offset = f.tell()
            head = f.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                raise _Damage(offset, "the file ends without its footer" if not head else "a record cut short")
            opcode, length = _RECORD_HEAD.unpack(head)
            body = f.read(min(length, size - f.tell()))  # a damaged length reads no more than the file holds
            if len(body) < length:
                if opcode == Opcode.CHUNK and summary_crc is None and self.salvage:
                    yield from self._cut_chunk(body, offset)
                raise _Damage(offset, f"a {_name(opcode)} record of {length:,} bytes cut short at {len(body):,}")
            if opcode == Opcode.FOOTER:
                footer = _parse(opcode, body, offset)
                summary_crc = zlib.crc32(head + body[:-4], summary_crc or 0)
                if footer.summary_start and footer.summary_crc and footer.summary_crc != summary_crc:
                    raise _Damage(offset, "a summary section that fails its CRC")
                if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    raise _Damage(offset + len(head) + length, "no closing magic after the footer")
                return
            if summary_crc is not None:  # the summary: indexes and copies of the data section's records
                summary_crc = zlib.crc32(body, zlib.crc32(head, summary_crc))
            elif opcode == Opcode.DATA_END:
                end = _parse(opcode, body, offset)
                if end.data_section_crc and end.data_section_crc != data_crc:
                    raise _Damage(offset, "a data section that fails its CRC")
                if self.salvage:
                    return  # all there is to salvage has been read
                summary_crc = 0
            else:
                data_crc = zlib.crc32(body, zlib.crc32(head, data_crc))
                if opcode == Opcode.CHUNK:
                    yield from self._chunk(_parse(opcode, body, offset), offset)
                elif opcode in _TOP_LEVEL:
                    yield _parse(opcode, body, offset)

    def _chunk(self, chunk: Chunk, offset: int) -> Iterator[Record]:
        """A whole chunk's records; in salvage a damaged one is skipped (noted) and reading goes on."""
        try:
            records = _chunk_records(_decompress(chunk, offset), offset)
        except _Damage as damage:
            if not self.salvage:
                raise
            self._note(f"skipped a chunk at byte {damage.offset:,}: {damage.problem}")
            return
        yield from records

    def _cut_chunk(self, body: bytes, offset: int) -> Iterator[Record]:
        """The complete records at the start of a chunk the file ends inside."""
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except (McapError, struct.error, ValueError):
            return
        yield from _chunk_records(_decompress(chunk, offset, partial=True), offset, partial=True)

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
                             channel.message_encoding, record.data, self.path)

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
