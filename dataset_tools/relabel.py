"""``relabel``: recompute target labels and rewards with the detector, on a log or a dataset.

Success is re-detected on every frame. Collisions cannot be seen in an image, so
a transition that terminated without success stays terminated.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from dataset_tools._lerobot import open_lerobot
from mghdata.errors import BadInputError, damaged_input
from mghdata.lerobot.bridge import IMAGE_KEY, NOT_A_FLIGHT_LOG
from mghdata.lerobot.folder import LeRobotFolder
from mghdata.log.copy import copy_log
from mghdata.log.reader import FlightLogReader, LogMessage, decode_image
from mghdata.log.schemas import TOPIC_CAMERA, TOPIC_DETECTION
from mghdata.outputs import check_output, staged_output
from mghdata.quadroom.target import DESIRED_GOAL, TargetDetector, goal_reached

_LABELS = ("observation.achieved_goal", "next.reward", "next.success", "next.done")


def relabel(path: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    check_output(out, overwrite, inputs=[path])  # before every frame is re-detected, not after
    return (relabel_dataset if Path(path).is_dir() else relabel_log)(path, out, overwrite)


def relabel_log(path: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    reader = FlightLogReader(path)
    with damaged_input(reader.path, NOT_A_FLIGHT_LOG):
        desired = np.asarray(reader.recording().get("desired_goal", DESIRED_GOAL), np.float32).reshape(4)
    detector = TargetDetector()
    latest: list[bytes] = []
    changed = [0, 0]  # labels rewritten, of which success flipped

    def rewrite(msg: LogMessage) -> bytes:
        with damaged_input(reader.path, NOT_A_FLIGHT_LOG):
            return relabelled(msg)

    def relabelled(msg: LogMessage) -> bytes:
        if msg.topic == TOPIC_CAMERA:
            latest[:] = [msg.image_bytes()]
        elif msg.topic == TOPIC_DETECTION and latest:
            old = msg.json()
            label = detector.detect(decode_image(latest[0]))
            success = bool(goal_reached(label.as_goal(), desired))
            new = {**old, "visible": label.visible, "center": np.float32([label.cx, label.cy]).tolist(),
                   "size": float(np.float32(label.size)), "success": success, "reward": float(success),
                   "detector": "aruco"}
            changed[0] += 1
            changed[1] += success != old.get("success")
            return json.dumps(new, separators=(",", ":")).encode()
        return msg.data

    with staged_output(out, overwrite, inputs=[path]) as staging:
        copy_log(reader, staging, rewrite)
    return {"labels": changed[0], "success_changed": changed[1], "path": str(out)}


def relabel_dataset(path: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    from lerobot.datasets.dataset_tools import modify_features

    dataset = open_lerobot(path)
    features = dataset.meta.features
    missing = [k for k in (IMAGE_KEY, *_LABELS) if k not in features]
    if missing:
        raise BadInputError(f"lacks {', '.join(missing)}; relabel works on QuadRoom datasets", path)
    detector = TargetDetector()
    columns: dict[str, list[np.ndarray]] = {k: [] for k in _LABELS}
    flipped = 0
    for episode in LeRobotFolder(path).iter_episodes():
        goals = np.stack([detector.detect(img).as_goal() for img in episode.images[IMAGE_KEY]])
        desired = episode.arrays["observation.desired_goal"]
        success = goal_reached(goals, desired)
        next_success = np.append(success[1:], False)
        old_success = episode.arrays["next.success"].reshape(-1).astype(bool)
        old_done = episode.arrays["next.done"].reshape(-1).astype(bool)
        columns["observation.achieved_goal"].append(goals)
        columns["next.success"].append(next_success[:, None])
        columns["next.reward"].append(next_success.astype(np.float32)[:, None])
        columns["next.done"].append((next_success | (old_done & ~old_success))[:, None])
        flipped += int(np.sum(next_success != old_success))
    values = {k: (_rows(np.concatenate(v)), features[k]) for k, v in columns.items()}
    with staged_output(out, overwrite, inputs=[path]) as staging:
        stripped = staging.with_name(staging.name + ".stripped")
        shutil.rmtree(stripped, ignore_errors=True)
        try:
            without = modify_features(dataset, remove_features=list(_LABELS), output_dir=stripped,
                                      repo_id=f"mghdata/{Path(out).name}")
            modify_features(without, add_features=values, output_dir=staging, repo_id=f"mghdata/{Path(out).name}")
        finally:
            shutil.rmtree(stripped, ignore_errors=True)
    return {"frames": int(sum(len(v) for v in columns["next.reward"])), "success_changed": flipped,
            "path": str(out)}


def _rows(array: np.ndarray) -> np.ndarray:
    """A (N, D) array as N row arrays: the shape lerobot's ``modify_features`` stores per frame."""
    if array.ndim == 1 or array.shape[1] == 1:
        return array
    rows = np.empty(len(array), dtype=object)
    rows[:] = list(array)
    return rows
