"""Copy an MCAP file record by record, optionally rewriting messages (recover, relabel)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from mghdata import __version__
from mghdata.log.reader import FlightLogReader, LogMessage

Rewrite = Callable[[LogMessage], bytes]


def copy_log(reader: FlightLogReader, out: str | Path, rewrite: Rewrite | None = None,
             chunk_size: int = 1 << 20) -> int:
    """Write every schema, channel, metadata and message ``reader`` yields to ``out``, in chunks of about
    ``chunk_size`` bytes.

    ``rewrite`` sees each message in file order and returns its new payload.
    Returns the number of messages written.
    """
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    count = 0
    with open(out, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        writer.start(profile="", library=f"mghdata {__version__}")
        for record in reader.records():
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                    dict(record.metadata))
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                data = record.data
                if rewrite is not None:
                    channel = reader.channels[record.channel_id]
                    schema = reader.schemas.get(channel.schema_id)
                    data = rewrite(LogMessage(channel.topic, record.log_time, schema.name if schema else "",
                                              channel.message_encoding, record.data, reader.path))
                writer.add_message(channel_ids[record.channel_id], record.log_time, data, record.publish_time,
                                   record.sequence)
                count += 1
        writer.finish()
    return count
