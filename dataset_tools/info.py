"""``info``: what a flight log or a dataset holds, for any MCAP file and any LeRobot dataset."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from mghdata.errors import damaged_input
from mghdata.lerobot.folder import LeRobotFolder
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_DETECTION, TOPIC_EPISODE


def info(path: str | Path) -> dict:
    """A summary dict; a folder is read as a LeRobot dataset, a file as MCAP."""
    return lerobot_info(path) if Path(path).is_dir() else mcap_info(path)


def mcap_info(path: str | Path) -> dict:
    reader = FlightLogReader(path)
    counts: Counter = Counter()
    schemas: dict[str, str] = {}
    outcomes: Counter = Counter()
    start = end = None
    for msg in reader.messages():
        counts[msg.topic] += 1
        schemas.setdefault(msg.topic, msg.schema_name or "(schemaless)")
        start = msg.log_time_ns if start is None else min(start, msg.log_time_ns)
        end = msg.log_time_ns if end is None else max(end, msg.log_time_ns)
        if msg.topic == TOPIC_EPISODE and msg.schema_name == "mghdata.Episode":
            body = msg.json()
            if body.get("event") == "end":
                outcomes[str(body.get("outcome", "unknown"))] += 1
    summary = {
        "kind": "mcap", "path": str(path), "messages": sum(counts.values()),
        "duration_s": 0.0 if start is None else (end - start) / 1e9,
        "topics": {t: {"messages": n, "schema": schemas[t]} for t, n in sorted(counts.items())},
        "metadata": sorted(reader.metadata),
    }
    if outcomes or TOPIC_ACTION in counts:
        episodes = sum(outcomes.values())
        summary.update(episodes=episodes, samples=counts[TOPIC_ACTION], outcomes=dict(outcomes))
        if TOPIC_DETECTION in counts or outcomes["success"]:  # a task with a success notion (not coverage)
            summary["success_rate"] = outcomes["success"] / episodes if episodes else 0.0
    recording = reader.recording()
    if recording:
        keys = ("source", "vehicle", "scenario", "pilot", "seed", "control_rate_hz", "camera_fps", "software_version")
        summary["recording"] = {k: recording[k] for k in keys if k in recording}
    return summary


def lerobot_info(path: str | Path) -> dict:
    folder = LeRobotFolder(path)
    lengths = folder.episode_lengths()
    frames = sum(lengths.values())
    summary = {
        "kind": "lerobot", "path": str(path), "codebase_version": folder.version, "fps": folder.fps,
        "robot_type": folder.info.get("robot_type"), "episodes": len(lengths), "frames": frames,
        "duration_s": frames / folder.fps if folder.fps else 0.0, "tasks": folder.tasks(),
        "features": {k: {"dtype": f["dtype"], "shape": list(f["shape"])} for k, f in folder.features.items()},
    }
    missing = folder.missing_files()
    if missing:
        summary["missing_files"] = len(missing)
    if "next.success" in folder.features and not missing:
        successes = _episode_successes(folder)
        summary["samples"] = frames - len(lengths)  # each episode's terminal frame starts no transition
        summary["success_rate"] = float(np.mean(list(successes.values()))) if successes else 0.0
    return summary


def _episode_successes(folder: LeRobotFolder) -> dict[int, bool]:
    """Whether each episode reached success, from the parquet columns alone (no images)."""
    import pyarrow.parquet as pq

    success: dict[int, bool] = {}
    for f in folder.data_files():
        with damaged_input(f, "unreadable parquet file"):
            table = pq.read_table(f, columns=["episode_index", "next.success"]).to_pydict()
            for episode, flag in zip(table["episode_index"], table["next.success"]):
                flag = flag[0] if isinstance(flag, list) and flag else flag
                success[episode] = success.get(episode, False) or bool(flag)
    return success


def format_info(summary: dict) -> str:
    """The summary as aligned lines, topics and features as a table."""
    lines = []
    for key, value in summary.items():
        if key in ("topics", "features"):
            continue
        if isinstance(value, float):
            value = f"{value:.3f}"
        lines.append(f"{key:>16}: {value}")
    if "topics" in summary:
        lines.append(f"{'topics':>16}:")
        for topic, t in summary["topics"].items():
            lines.append(f"{'':>18}{topic:<32} {t['messages']:>8}  {t['schema']}")
    if "features" in summary:
        lines.append(f"{'features':>16}:")
        for name, f in summary["features"].items():
            lines.append(f"{'':>18}{name:<32} {f['dtype']:>8}  {f['shape']}")
    return "\n".join(lines)
