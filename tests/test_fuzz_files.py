"""Damaged and hostile files fed to the readers: each ends in a :class:`BadInputError` or a valid result, never
another exception.

Truncations and byte flips of a real flight log (ours, re-chunked as a long recording is, and the third-party
samples in shared/data), well-framed logs whose messages are not what they claim, and a LeRobot dataset with a
mangled ``meta/info.json`` or parquet file, through the MCAP reader, ``info``, ``validate`` and ``recover``.
A small, fixed budget here (derandomised, so CI sees the same examples every run); ``-m slow`` runs many more.
"""

from __future__ import annotations

import json
import shutil
import struct
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import MessageIndex

from conftest import SHARED_DATA
from dataset_tools.info import info
from dataset_tools.recover import recover
from dataset_tools.validate import validate
from mghdata.errors import BadInputError
from mghdata.log.copy import copy_log
from mghdata.log.reader import FlightLogReader

THIRD_PARTY = sorted((SHARED_DATA / "mcap").rglob("*.mcap")) if SHARED_DATA.exists() else []


def budgets(long: int = 1500, quick: int = 40) -> list:
    """``quick`` examples in the default suite, ``long`` under ``-m slow`` (fewer where an example converts)."""
    return [pytest.param(quick, id="quick"), pytest.param(long, id="long", marks=pytest.mark.slow)]


def fuzz(budget: int, strategy: st.SearchStrategy, check: Callable[..., None]) -> None:
    """Run ``check`` on ``budget`` examples of ``strategy``, the same examples every run."""
    settings(max_examples=budget, deadline=None, derandomize=True, database=None, print_blob=True,
             suppress_health_check=list(HealthCheck))(given(strategy)(check))()


def valid_or_bad_input(call: Callable[[], object]) -> object | None:
    """What ``call`` returns, or ``None`` when it refused the input in one :class:`BadInputError`; any other
    exception fails the test with its traceback."""
    try:
        return call()
    except BadInputError as exc:
        assert "\n" not in str(exc) and exc.path is not None, str(exc)
        return None


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in FlightLogReader(path).messages()]


def assert_readable_everywhere(path: Path) -> int:
    """A recovered file reads cleanly with ours and with the ``mcap`` package's own (seeking) reader."""
    ours = messages(path)
    with open(path, "rb") as f:
        theirs = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert ours == theirs
    return len(ours)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def log(work: Path) -> Path:
    """Two simulated episodes re-chunked into ~20 chunks, as a long live recording is (one per second)."""
    from mghdata.quadroom.pilots import ExpertPilot
    from mghdata.quadroom.room import CameraSpec
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad

    raw, path = work / "raw.mcap", work / "log.mcap"
    record(SimQuad(SimConfig(camera=CameraSpec(48, 36), camera_fps=5.0)), ExpertPilot(), raw,
           RecordBudget(episodes=2), seed=3, progress=False)
    copy_log(FlightLogReader(raw), path, chunk_size=16_000)
    return path


@pytest.fixture(scope="module")
def complete_before(log: Path) -> Callable[[int], int]:
    """How many messages lie in chunks that end at or before a byte offset: what a cut there must keep."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    ends, count, counts = [], 0, []
    with open(log, "rb") as f:
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            for offset in index.message_index_offsets.values():  # each channel's index of this chunk
                f.seek(offset + 9)  # past the record's opcode and length
                count += len(MessageIndex.read(ReadDataStream(f)).records)
            ends.append(index.chunk_start_offset + index.chunk_length)
            counts.append(count)
    assert len(ends) >= 10
    return lambda cut: max([n for end, n in zip(ends, counts) if end <= cut], default=0)


@pytest.mark.parametrize("budget", budgets())
def test_a_cut_log_is_refused_in_one_line_and_recovers_every_complete_chunk(
        budget: int, log: Path, work: Path, complete_before: Callable[[int], int]) -> None:
    data, original = log.read_bytes(), messages(log)

    def check(cut: int) -> None:
        path, out = work / "cut.mcap", work / "cut-recovered.mcap"
        path.write_bytes(data[:cut])
        out.unlink(missing_ok=True)
        summary = valid_or_bad_input(lambda: info(path))
        assert summary is None or cut == len(data)
        result = valid_or_bad_input(lambda: recover(path, out, overwrite=True))
        if result is None:  # nothing to salvage: no complete message before the cut
            assert complete_before(cut) == 0 and not out.exists()
            return
        kept = messages(out)
        assert kept == original[: len(kept)], "a recovered message was invented or reordered"
        assert len(kept) >= complete_before(cut), "a complete chunk was lost"
        assert assert_readable_everywhere(out) == result["messages"] == len(kept)

    fuzz(budget, st.integers(0, len(data)), check)


def test_recover_keeps_every_message_of_a_log_without_its_footer_and_skips_only_a_corrupt_chunk(
        log: Path, work: Path) -> None:
    data, original = log.read_bytes(), messages(log)
    with open(log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)  # the footer's first field
    no_footer = work / "no-footer.mcap"
    no_footer.write_bytes(data[: summary_start - 13])  # as kill -9 leaves it: no data end, summary or footer
    result = recover(no_footer, work / "no-footer-recovered.mcap")
    assert result["was_truncated"] and messages(work / "no-footer-recovered.mcap") == original
    middle = chunks[len(chunks) // 2]
    end = middle.chunk_start_offset + middle.chunk_length
    corrupt = work / "corrupt-chunk.mcap"  # the last compressed bytes of a middle chunk inverted: its CRC fails
    corrupt.write_bytes(data[: end - 40] + bytes(b ^ 0xFF for b in data[end - 40: end - 8]) + data[end - 8:])
    result = recover(corrupt, work / "corrupt-recovered.mcap")
    kept = messages(work / "corrupt-recovered.mcap")
    assert result["was_truncated"] and "skipped a chunk" in result["damage"]
    assert 0 < len(original) - len(kept) < len(original) // 4 and set(kept) <= set(original)
    assert assert_readable_everywhere(work / "corrupt-recovered.mcap") == len(kept)


flips = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4)


def _flipped(data: bytes, where: list[tuple[float, int]], start: int = 0) -> bytes:
    out = bytearray(data)
    for at, mask in where:
        i = start + int(at * (len(out) - start))
        out[i] ^= mask
    return bytes(out)


@pytest.mark.parametrize("budget", budgets())
def test_a_flipped_log_is_refused_in_one_line_or_read_and_recovers_to_a_valid_file(
        budget: int, log: Path, work: Path) -> None:
    data = log.read_bytes()

    def check(where: list[tuple[float, int]], region: str) -> None:
        if region == "head":  # the header, metadata, schemas and channels, the first chunk's header
            body = _flipped(data[:2_000], where) + data[2_000:]
        else:  # anywhere, or the summary and footer
            body = _flipped(data, where, 0 if region == "anywhere" else len(data) - 2_000)
        path, out = work / "flipped.mcap", work / "flipped-recovered.mcap"
        path.write_bytes(body)
        valid_or_bad_input(lambda: info(path))
        valid_or_bad_input(lambda: validate(path))
        if valid_or_bad_input(lambda: recover(path, out, overwrite=True)) is not None:
            assert_readable_everywhere(out)

    fuzz(budget, st.tuples(flips, st.sampled_from(["anywhere", "head", "tail"])), lambda args: check(*args))


@pytest.mark.parametrize("budget", budgets(150, quick=4))
def test_a_cut_or_flipped_log_converts_or_fails_in_one_line_leaving_no_output(budget: int, log: Path,
                                                                              work: Path) -> None:
    from mghdata.lerobot.bridge import mcap_to_lerobot

    data = log.read_bytes()

    def check(cut: float, where: list[tuple[float, int]]) -> None:
        path, out = work / "to-convert.mcap", work / "converted"
        path.write_bytes(_flipped(data, where)[: int(cut * len(data))] if cut < 1 else _flipped(data, where))
        shutil.rmtree(out, ignore_errors=True)
        if valid_or_bad_input(lambda: mcap_to_lerobot(path, out, image_size=16, progress=False)) is None:
            assert not out.exists() and [p.name for p in work.iterdir() if p.name.startswith(".converted")] == []

    fuzz(budget, st.tuples(st.floats(0.5, 1), st.lists(st.tuples(st.floats(0, 1, exclude_max=True),
                                                                 st.integers(1, 255)), max_size=2)),
         lambda args: check(*args))


@pytest.mark.skipif(not THIRD_PARTY, reason="the third-party samples in shared/data are not present")
@pytest.mark.parametrize("budget", budgets())
def test_third_party_logs_cut_or_flipped_read_or_fail_in_one_line(budget: int, work: Path) -> None:
    def check(index: int, cut: float, where: list[tuple[float, int]]) -> None:
        data = THIRD_PARTY[index % len(THIRD_PARTY)].read_bytes()
        path, out = work / "foreign.mcap", work / "foreign-recovered.mcap"
        path.write_bytes(_flipped(data, where)[: max(1, int(cut * len(data)))] if cut < 1 else _flipped(data, where))
        valid_or_bad_input(lambda: messages(path))
        valid_or_bad_input(lambda: info(path))
        if valid_or_bad_input(lambda: recover(path, out, overwrite=True)) is not None:
            assert_readable_everywhere(out)

    fuzz(budget, st.tuples(st.integers(0, 10_000), st.one_of(st.just(1.0), st.floats(0, 1)), flips),
         lambda args: check(*args))


json_values = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                                       max_size=3),
                           max_leaves=6)


@pytest.mark.parametrize("budget", budgets(300))
def test_a_log_whose_messages_are_not_ours_is_read_or_refused_in_one_line(budget: int, log: Path,
                                                                          work: Path) -> None:
    from mghdata.lerobot.bridge import mcap_to_lerobot

    def check(changes: list[tuple[int, str | None, object]], convert: bool) -> None:
        by_index = {i % 400: (key, value) for i, key, value in changes}
        seen = [0]

        def rewrite(msg: object) -> bytes:
            seen[0] += 1
            if msg.encoding != "json" or seen[0] not in by_index:
                return msg.data
            key, value = by_index[seen[0]]
            body = json.loads(msg.data)
            if key is None:
                body = value  # the whole message
            elif key in body or not body:
                body[key] = value
            return json.dumps(body).encode() if not isinstance(value, str) or key is not None else value.encode()

        path = work / "hostile.mcap"
        copy_log(FlightLogReader(log), path, rewrite)
        valid_or_bad_input(lambda: info(path))
        valid_or_bad_input(lambda: validate(path))
        if convert:
            valid_or_bad_input(lambda: mcap_to_lerobot(path, work / "hostile-ds", image_size=16, overwrite=True,
                                                       progress=False))

    keys = st.sampled_from([None, "episode", "event", "step", "outcome", "velocity", "acceleration", "center",
                            "size", "visible", "success", "reward", "values"])
    changes = st.lists(st.tuples(st.integers(0, 399), keys, json_values), min_size=1, max_size=6)
    convert = st.booleans() if budget > 100 else st.just(False)  # lerobot's writing is slow: long runs only
    fuzz(budget, st.tuples(changes, convert), lambda args: check(*args))


@pytest.fixture(scope="module")
def dataset(log: Path, work: Path) -> Path:
    from mghdata.lerobot.bridge import mcap_to_lerobot

    out = work / "ds"
    mcap_to_lerobot(log, out, image_size=16, progress=False)
    return out


def _mangled_dataset(dataset: Path, work: Path, name: str, damage: Callable[[Path], None]) -> Path:
    copy = work / name
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(dataset, copy)
    damage(copy)
    return copy


@pytest.mark.parametrize("budget", budgets())
def test_a_dataset_with_a_mangled_info_json_is_read_or_refused_in_one_line(budget: int, dataset: Path,
                                                                           work: Path) -> None:
    from mghdata.lerobot.folder import LeRobotFolder

    text = (dataset / "meta" / "info.json").read_text()
    info_json = json.loads(text)
    paths = [(k,) for k in info_json] + [("features", f, k) for f in info_json["features"]
                                         for k in ("dtype", "shape", "names")]

    def check(path_index: int, value: object, cut: float | None) -> None:
        def damage(root: Path) -> None:
            target = root / "meta" / "info.json"
            if cut is not None:  # the text cut short
                target.write_text(text[: int(cut * len(text))])
                return
            doc, keys = json.loads(text), paths[path_index % len(paths)]
            node = doc
            for key in keys[:-1]:
                node = node[key]
            node[keys[-1]] = value
            target.write_text(json.dumps(doc))

        root = _mangled_dataset(dataset, work, "mangled-info", damage)
        folder = valid_or_bad_input(lambda: LeRobotFolder(root))
        if folder is not None:
            valid_or_bad_input(folder.missing_files)
        valid_or_bad_input(lambda: info(root))

    fuzz(budget, st.tuples(st.integers(0, 1000), json_values, st.none() | st.floats(0, 1, exclude_max=True)),
         lambda args: check(*args))


@pytest.mark.parametrize("budget", budgets(300))
def test_a_dataset_with_a_damaged_parquet_file_is_read_or_refused_in_one_line(budget: int, dataset: Path,
                                                                              work: Path) -> None:
    files = sorted(p.relative_to(dataset) for p in dataset.rglob("*.parquet"))

    def check(which: int, cut: float, where: list[tuple[float, int]]) -> None:
        def damage(root: Path) -> None:
            target = root / files[which % len(files)]
            data = _flipped(target.read_bytes(), where) if where else target.read_bytes()
            target.write_bytes(data[: int(cut * len(data))] if cut < 1 else data)

        root = _mangled_dataset(dataset, work, "mangled-parquet", damage)
        valid_or_bad_input(lambda: info(root))
        if budget > 100:  # validate reads every episode through lerobot: long runs only
            valid_or_bad_input(lambda: validate(root))

    fuzz(budget, st.tuples(st.integers(0, 100), st.one_of(st.just(1.0), st.floats(0, 1)), st.lists(
        st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), max_size=3)), lambda args: check(*args))
