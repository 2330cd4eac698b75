"""MCAP <-> LeRobot through lerobot itself, the v2.1 third-party dataset, the transition loader."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import shared_data
from mghdata.errors import BadArgumentError, BadInputError, OutputExistsError
from mghdata.lerobot.bridge import lerobot_to_mcap, mcap_to_lerobot
from mghdata.lerobot.transitions import load_transitions
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_CAMERA, TOPIC_DETECTION, TOPIC_STATE


def _streams(path: Path) -> dict[str, list]:
    """Per-step actions, states and rewards, and per-tick images, of a log."""
    out: dict[str, list] = {"action": [], "state": [], "reward": [], "image": []}
    latest = None
    for msg in FlightLogReader(path).messages():
        if msg.topic == TOPIC_CAMERA:
            latest = msg.image()
            continue
        if msg.topic not in (TOPIC_ACTION, TOPIC_STATE, TOPIC_DETECTION):
            continue
        body = msg.json()
        key = (body["episode"], body["step"])
        if msg.topic == TOPIC_ACTION:
            out["action"].append((key, body["values"]))
        elif msg.topic == TOPIC_STATE:
            out["state"].append((key, body["velocity"] + body["acceleration"]))
            out["image"].append((key, latest))
        else:
            out["reward"].append((key, body["reward"]))
    return out


def test_round_trip_keeps_actions_states_rewards_exactly(sim_log: Path, quad_dataset: Path, tmp_path: Path) -> None:
    back = tmp_path / "back.mcap"
    lerobot_to_mcap(quad_dataset, back, progress=False)
    original, returned = _streams(sim_log), _streams(back)
    for key in ("action", "state", "reward"):
        assert returned[key] == original[key], key
    assert sum(r for _, r in original["reward"]) >= 1  # the flights hold successes, so rewards are tested
    # images: the dataset's 32x32 frames come back losslessly; they match the camera frames resized
    for (k1, small), (k2, big) in zip(returned["image"], original["image"]):
        assert k1 == k2
        resized = cv2.resize(big, (32, 32), interpolation=cv2.INTER_AREA).astype(int)
        assert np.abs(small.astype(int) - resized).mean() < 2.0
    # and the log that came back converts again, to the same dataset
    again = load_transitions(mcap_to_lerobot(back, tmp_path / "again", image_size=32, progress=False).path)
    first = load_transitions(quad_dataset)
    assert np.array_equal(again.images, first.images) and np.array_equal(again.actions, first.actions)
    # the batched image embedding used while converting is lerobot's own again afterwards
    import lerobot.datasets.lerobot_dataset as writer
    from lerobot.datasets.utils import embed_images

    assert writer.embed_images is embed_images


def test_dataset_loads_in_lerobot_offline(quad_dataset: Path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("mghdata/room", root=quad_dataset, video_backend="pyav")
    frame = ds[3]
    assert frame["observation.image"].shape == (3, 32, 32)
    assert frame["observation.state"].shape == (6,)
    assert frame["action"].shape == (4,)
    assert frame["task"].startswith("Fly to the target")
    assert ds.meta.total_episodes == 8 and ds.fps == 5


def test_transitions_pair_each_frame_with_the_next(quad_dataset: Path) -> None:
    t = load_transitions(quad_dataset)
    assert len(t) == len(t.images) - 8  # one terminal frame per episode starts no transition
    assert np.all(t.episode_index[t.index] == t.episode_index[t.next_index])
    assert np.all(t.next_index == t.index + 1)
    batch = t.sample(16, np.random.default_rng(0))
    assert batch["image"].shape == (16, 32, 32, 3) and batch["next_state"].shape == (16, 6)
    # a reward of 1 means the next frame's label is a success; the episode ends there
    rewarded = np.flatnonzero(t.rewards == 1)
    assert len(rewarded) >= 1
    from mghdata.quadroom.target import goal_reached

    assert goal_reached(t.achieved_goals[t.next_index[rewarded]], t.desired_goals[t.index[rewarded]]).all()
    assert t.dones[rewarded].all()


def test_third_party_v21_dataset_converts_to_mcap(tmp_path: Path) -> None:
    root = shared_data("lerobot", "G1-policy-train_v2.1")
    out = tmp_path / "g1.mcap"
    summary = lerobot_to_mcap(root, out, episodes=[1, 2], progress=False)
    assert summary.episodes == 2 and summary.frames == 393 + 343
    counts: dict[str, int] = {}
    first_image = None
    for msg in FlightLogReader(out).messages():
        counts[msg.topic] = counts.get(msg.topic, 0) + 1
        if msg.topic == "/observation.images.cam_high" and first_image is None:
            first_image = msg.image()
        if msg.topic == "/observation.state" and counts[msg.topic] == 1:
            body = msg.json()
            assert len(body["values"]) == 26 and body["names"][0] == "kLeftShoulderPitch"
    assert counts["/observation.images.cam_high"] == 736 and counts["/action"] == 736
    assert first_image.shape == (480, 640, 3) and first_image.std() > 10  # real decoded video, not blank


def test_missing_parquet_is_named(tmp_path: Path, quad_dataset: Path) -> None:
    with pytest.raises(BadInputError, match=r"episode_000000\.parquet.*--episodes"):
        lerobot_to_mcap(shared_data("lerobot", "G1-policy-train_v2.1"), tmp_path / "x.mcap", progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(quad_dataset, broken)
    next((broken / "data").rglob("*.parquet")).unlink()
    with pytest.raises(BadInputError, match="missing"):
        lerobot_to_mcap(broken, tmp_path / "y.mcap", progress=False)
    assert not (tmp_path / "y.mcap").exists()


def test_log_without_camera_is_refused(tmp_path: Path) -> None:
    path = shared_data("mcap", "conformance", "OneMessage", "OneMessage.mcap")
    with pytest.raises(BadInputError, match="no camera topic"):
        mcap_to_lerobot(path, tmp_path / "ds", progress=False)
    assert not (tmp_path / "ds").exists()


def test_impossible_image_size_and_existing_output(sim_log: Path, quad_dataset: Path) -> None:
    with pytest.raises(BadArgumentError, match="image-size"):
        mcap_to_lerobot(sim_log, quad_dataset.parent / "new", image_size=3, progress=False)
    before = sorted(p.name for p in quad_dataset.rglob("*"))
    with pytest.raises(OutputExistsError):
        mcap_to_lerobot(sim_log, quad_dataset, progress=False)
    assert sorted(p.name for p in quad_dataset.rglob("*")) == before
