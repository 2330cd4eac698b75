"""The MCAP log: our writer and reader, the conformance suite, real ROS 2 bags, damage."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from conftest import shared_data
from dataset_tools.info import info
from dataset_tools.recover import recover
from dataset_tools.validate import validate
from mghdata.errors import BadInputError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_CAMERA, TOPIC_STATE
from mghdata.log.writer import FlightLogWriter


def _conformance_files() -> list[Path]:
    root = shared_data("mcap", "conformance")
    return sorted(root.rglob("*.mcap"))


def _expected_records(mcap: Path) -> tuple[list[tuple[str, int, bytes]], dict[str, dict]]:
    spec = json.loads(mcap.with_suffix(".json").read_text())["records"]
    fields = [(r["type"], dict(r["fields"])) for r in spec]
    topics = {f["id"]: f["topic"] for kind, f in fields if kind == "Channel"}
    messages = [(topics[f["channel_id"]], int(f["log_time"]), bytes(int(b) for b in f["data"]))
                for kind, f in fields if kind == "Message"]
    metadata = {f["name"]: f["metadata"] for kind, f in fields if kind == "Metadata"}
    return messages, metadata


def test_reads_every_conformance_file_exactly() -> None:
    files = _conformance_files()
    assert len(files) >= 15
    for mcap in files:
        reader = FlightLogReader(mcap)
        got = [(m.topic, m.log_time_ns, m.data) for m in reader.messages()]
        messages, metadata = _expected_records(mcap)
        assert got == messages, mcap.name
        assert reader.metadata == metadata, mcap.name
        assert info(mcap)["messages"] == len(messages)


def test_channels_without_summary_quirk_reads_linearly() -> None:
    # The mcap package's seeking reader raises KeyError on this variant; ours reads it.
    path = shared_data("mcap", "conformance", "OneMessage", "OneMessage-ch-chx-mx.mcap")
    with open(path, "rb") as f, pytest.raises(KeyError):
        list(make_reader(f).iter_messages())
    assert [m.topic for m in FlightLogReader(path).messages()] == ["example"]


@pytest.mark.parametrize("bag", ["talker/talker.mcap", "cdr_test/cdr_test_0.mcap"])
def test_reads_real_ros2_bags(bag: str) -> None:
    path = shared_data("mcap", "rosbag2", *bag.split("/"))
    summary = info(path)
    assert summary["messages"] > 0
    assert all(t["schema"] for t in summary["topics"].values())
    assert validate(path) == []


def test_writer_round_trip_and_foxglove_schemas(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    from mghdata.quadroom.room import CameraSpec, RoomRenderer, rotation_from_rpy

    image = RoomRenderer().render(CameraSpec(64, 48), np.array([1.0, 0.0, 1.2]), rotation_from_rpy(0, 0, 0))
    with FlightLogWriter(path, {"source": "test", "seed": 3}) as log:
        log.write_image(1_000, image)
        log.write_json(TOPIC_STATE, 2_000, {"episode": 0, "step": 0, "velocity": [1.0, 2.0, 3.0],
                                            "acceleration": [0.0, 0.0, 0.0]})
        log.write_pose(2_000, np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, np.pi / 2]))
    reader = FlightLogReader(path)
    messages = list(reader.messages())
    assert [m.topic for m in messages] == [TOPIC_CAMERA, TOPIC_STATE, "/vehicle/pose"]
    assert [m.schema_name for m in messages] == ["foxglove.CompressedImage", "mghdata.VehicleState",
                                                 "foxglove.PoseInFrame"]
    assert np.abs(messages[0].image().astype(int) - image).mean() < 8  # JPEG 4:4:4 at quality 90
    assert messages[1].json()["velocity"] == [1.0, 2.0, 3.0]
    assert reader.recording() == {"source": "test", "seed": 3}
    with open(path, "rb") as f:  # the file is complete: chunked, zstd, indexed
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)


@pytest.mark.parametrize("content,problem", [
    (b"\x89PNG\r\n\x1a\n" + b"\0" * 100, "a PNG image"),
    (b"", "an empty file"),
    (b"hello world, not an mcap", "unrecognised data"),
])
def test_wrong_kind_of_file_is_named(tmp_path: Path, content: bytes, problem: str) -> None:
    path = tmp_path / "flight.mcap"
    path.write_bytes(content)
    with pytest.raises(BadInputError, match=problem) as err:
        FlightLogReader(path)
    assert str(path) in str(err.value)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="no such file"):
        FlightLogReader(tmp_path / "nope.mcap")


def test_truncated_log_is_refused_then_recovered(sim_log: Path, tmp_path: Path) -> None:
    data = sim_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BadInputError, match="truncated or corrupt.*recover"):
        info(cut)
    result = recover(cut, tmp_path / "recovered.mcap")
    assert result["was_truncated"] and result["messages"] > 0
    recovered = [(m.topic, m.log_time_ns, m.data) for m in FlightLogReader(tmp_path / "recovered.mcap").messages()]
    original = [(m.topic, m.log_time_ns, m.data) for m in FlightLogReader(sim_log).messages()]
    assert recovered == original[: len(recovered)]  # a prefix: nothing invented, nothing reordered
    assert len(recovered) > len(original) // 3


def test_corrupt_chunk_is_refused(sim_log: Path, tmp_path: Path) -> None:
    data = bytearray(sim_log.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(BadInputError, match="truncated or corrupt"):
        list(FlightLogReader(bad).messages())


def test_recover_refuses_to_overwrite(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    shutil.copy(sim_log, out)
    from mghdata.errors import OutputExistsError

    with pytest.raises(OutputExistsError):
        recover(sim_log, out)
    assert out.read_bytes() == sim_log.read_bytes()
