"""``FlightLogWriter``: chunked, zstd-compressed MCAP that survives a crash.

The ``mcap`` writer keeps the open chunk in memory; we close a chunk and flush it
to the OS whenever it reaches ``chunk_size`` bytes or ``flush_interval`` seconds of
wall time, so ``kill -9`` loses at most the chunk in progress and every earlier
chunk is salvaged by ``mghdata dataset recover``. A clean exit (including Ctrl-C,
through the context manager) writes the summary and index.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from mghdata import __version__
from mghdata.log.schemas import (
    JSON_SCHEMAS,
    RECORDING_METADATA,
    TOPIC_CAMERA,
    TOPIC_POSE,
    TOPIC_SCHEMAS,
    TOPIC_VIDEO,
    WORLD_FRAME,
)


def encode_image(rgb: np.ndarray, fmt: str = "jpeg", quality: int = 90) -> bytes:
    """JPEG without chroma subsampling (the posters' colour edges survive a resize to 64x64
    about five times better than with 4:2:0), or lossless PNG."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if fmt == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality,
                                             cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444])
    if not ok:
        raise ValueError(f"{fmt} encoding failed")
    return buf.tobytes()


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of ZYX Euler angles."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


_PROTOBUF_TYPES = {cls.DESCRIPTOR.full_name: cls for cls in (CompressedImage, CompressedVideo, PoseInFrame)}


class FlightLogWriter:
    """Writes one recording session; use as a context manager so the file is always finished."""

    def __init__(self, path: str | Path, recording: dict, chunk_size: int = 1 << 20,
                 flush_interval: float = 1.0, jpeg_quality: int = 90) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        # The mcap writer never closes a chunk by itself; _maybe_flush decides.
        self._writer = Writer(self._file, chunk_size=1 << 62, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"mghdata {__version__}")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._pending_bytes = 0
        self._last_flush = time.monotonic()
        self._chunk_size = chunk_size
        self._flush_interval = flush_interval
        self.jpeg_quality = jpeg_quality
        self.message_count = 0
        self._closed = False
        self.write_metadata(RECORDING_METADATA, recording)
        self._flush()

    def _schema(self, name: str) -> int:
        """Register a schema once: a Foxglove protobuf type or one of our JSON schemas."""
        if name not in self._schemas:
            if name in _PROTOBUF_TYPES:
                data = build_file_descriptor_set(_PROTOBUF_TYPES[name]).SerializeToString()
                self._schemas[name] = self._writer.register_schema(name, "protobuf", data)
            else:
                self._schemas[name] = self._writer.register_schema(
                    name, "jsonschema", json.dumps(JSON_SCHEMAS[name]).encode())
        return self._schemas[name]

    def _add(self, topic: str, schema: str, log_time_ns: int, data: bytes) -> None:
        if topic not in self._channels:
            encoding = "protobuf" if schema in _PROTOBUF_TYPES else "json"
            self._channels[topic] = self._writer.register_channel(topic, encoding, self._schema(schema))
        self._writer.add_message(self._channels[topic], log_time_ns, data, log_time_ns)
        self.message_count += 1
        self._pending_bytes += len(data)
        if (self._pending_bytes >= self._chunk_size
                or time.monotonic() - self._last_flush >= self._flush_interval):
            self._flush()

    def _flush(self) -> None:
        self._writer.flush()
        self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def write_metadata(self, name: str, values: dict) -> None:
        """A metadata record, values JSON-encoded unless strings (read back by ``FlightLogReader.metadata``)."""
        self._writer.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()})

    def write_json(self, topic: str, log_time_ns: int, message: dict, schema: str | None = None) -> None:
        """Log a JSON message; the schema defaults to the topic's own (see ``schemas``)."""
        self._add(topic, schema or TOPIC_SCHEMAS[topic], log_time_ns,
                  json.dumps(message, separators=(",", ":")).encode())

    def write_image(self, log_time_ns: int, image: np.ndarray | bytes, topic: str = TOPIC_CAMERA,
                    frame_id: str = "camera", fmt: str = "jpeg") -> None:
        """Log a camera frame: RGB pixels (encoded as ``fmt``) or bytes already in that format."""
        msg = CompressedImage(frame_id=frame_id, format=fmt)
        msg.timestamp.FromNanoseconds(log_time_ns)
        msg.data = image if isinstance(image, bytes) else encode_image(image, fmt, self.jpeg_quality)
        self._add(topic, "foxglove.CompressedImage", log_time_ns, msg.SerializeToString())

    def write_video(self, log_time_ns: int, access_unit: bytes, topic: str = TOPIC_VIDEO,
                    frame_id: str = "camera", fmt: str = "h264") -> None:
        """Log one Annex-B access unit as received, so the stream is kept without re-encoding."""
        msg = CompressedVideo(frame_id=frame_id, format=fmt, data=access_unit)
        msg.timestamp.FromNanoseconds(log_time_ns)
        self._add(topic, "foxglove.CompressedVideo", log_time_ns, msg.SerializeToString())

    def write_pose(self, log_time_ns: int, position: np.ndarray, attitude: np.ndarray) -> None:
        msg = PoseInFrame(frame_id=WORLD_FRAME)
        msg.timestamp.FromNanoseconds(log_time_ns)
        p = msg.pose.position
        p.x, p.y, p.z = (float(v) for v in position)
        q = msg.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_from_rpy(*(float(a) for a in attitude))
        self._add(TOPIC_POSE, "foxglove.PoseInFrame", log_time_ns, msg.SerializeToString())

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
