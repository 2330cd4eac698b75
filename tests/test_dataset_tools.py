"""Dataset tools on real LeRobot datasets and logs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.info import info
from dataset_tools.merge import merge
from dataset_tools.relabel import relabel
from dataset_tools.split import split
from dataset_tools.subsample import choose_episodes, subsample
from dataset_tools.validate import validate
from mghdata.errors import BadArgumentError
from mghdata.lerobot.folder import LeRobotFolder
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_DETECTION
from train.run import dataset_hash


def test_info_counts_episodes_samples_and_success(sim_log: Path, quad_dataset: Path) -> None:
    log, ds = info(sim_log), info(quad_dataset)
    assert log["episodes"] == ds["episodes"] == 8
    assert log["samples"] == ds["samples"]
    assert log["success_rate"] == ds["success_rate"]
    assert 0 < log["success_rate"] < 1 or log["success_rate"] == 1
    assert ds["frames"] == ds["samples"] + 8


def test_choose_episodes_is_seeded_whole_and_within_budget() -> None:
    lengths = {i: 10 + i for i in range(20)}
    a, b, c = choose_episodes(lengths, 100, 0), choose_episodes(lengths, 100, 0), choose_episodes(lengths, 100, 1)
    assert a == b and a != c
    assert 100 - min(lengths.values()) < sum(lengths[e] for e in a) <= 100


def test_subsample_writes_whole_episodes(quad_dataset: Path, tmp_path: Path) -> None:
    total = info(quad_dataset)["samples"]
    result = subsample(quad_dataset, tmp_path / "small", samples=total // 2, seed=3)
    small = info(tmp_path / "small")
    assert small["samples"] == result["samples"] <= total // 2
    assert small["episodes"] == result["episodes"] < 8
    assert validate(tmp_path / "small") == []
    with pytest.raises(BadArgumentError):
        subsample(quad_dataset, tmp_path / "zero", samples=0)
    with pytest.raises(BadArgumentError, match="has"):
        subsample(quad_dataset, tmp_path / "huge", samples=10 * total)


def test_split_puts_each_episode_in_exactly_one_part(quad_dataset: Path, tmp_path: Path) -> None:
    split(quad_dataset, tmp_path / "parts", val_fraction=0.25, seed=0)
    train, val = info(tmp_path / "parts" / "train"), info(tmp_path / "parts" / "val")
    assert train["episodes"] + val["episodes"] == 8 and val["episodes"] == 2
    assert train["frames"] + val["frames"] == info(quad_dataset)["frames"]


def test_merge_adds_up(quad_dataset: Path, tmp_path: Path) -> None:
    merge([quad_dataset, quad_dataset], tmp_path / "double")
    merged = info(tmp_path / "double")
    assert merged["episodes"] == 16 and merged["frames"] == 2 * info(quad_dataset)["frames"]
    assert validate(tmp_path / "double") == []


def test_relabel_log_reproduces_the_recorders_labels(sim_log: Path, tmp_path: Path) -> None:
    result = relabel(sim_log, tmp_path / "relabelled.mcap")
    assert result["labels"] > 0 and result["success_changed"] == 0
    a = [m.json() for m in FlightLogReader(sim_log).messages([TOPIC_DETECTION])]
    b = [m.json() for m in FlightLogReader(tmp_path / "relabelled.mcap").messages([TOPIC_DETECTION])]
    assert a == b


def test_relabel_dataset_finds_success_in_training_images(quad_dataset: Path, tmp_path: Path) -> None:
    result = relabel(quad_dataset, tmp_path / "relabelled")
    before = LeRobotFolder(quad_dataset)
    after = LeRobotFolder(tmp_path / "relabelled")
    assert after.features.keys() == before.features.keys()
    assert validate(tmp_path / "relabelled") == []
    # 32x32 images are coarser than the 160x120 frames the recorder labelled: most labels agree
    old = np.concatenate([e.arrays["next.success"] for e in before.iter_episodes()])
    new = np.concatenate([e.arrays["next.success"] for e in after.iter_episodes()])
    assert result["success_changed"] == int(np.sum(old != new)) <= max(2, len(old) // 20)


def test_validate_names_each_problem(quad_dataset: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(quad_dataset, broken)
    info_path = broken / "meta" / "info.json"
    meta = json.loads(info_path.read_text())
    meta["total_frames"] += 5
    info_path.write_text(json.dumps(meta))
    assert any("info.json says" in p for p in validate(broken))
    next((broken / "data").rglob("*.parquet")).unlink()
    assert any(p.startswith("missing file data/") for p in validate(broken))


def test_dataset_hash_is_content_not_json_key_order(tmp_path: Path) -> None:
    """lerobot writes stats.json keys in set order; the same data must keep its provenance hash."""
    versions = {"a": {"x": [1.0], "y": [2.0]}, "b": {"y": [2.0], "x": [1.0]}, "c": {"x": [1.0], "y": [3.0]}}
    for name, stats in versions.items():
        (tmp_path / name / "meta").mkdir(parents=True)
        (tmp_path / name / "meta" / "stats.json").write_text(json.dumps(stats))
        (tmp_path / name / "data.parquet").write_bytes(b"PAR1\x00\x01")
    assert dataset_hash(tmp_path / "a") == dataset_hash(tmp_path / "b")
    assert dataset_hash(tmp_path / "a") != dataset_hash(tmp_path / "c")
