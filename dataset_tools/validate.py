"""``validate``: structural checks of a flight log or a dataset; each failure is named.

An empty list means valid. File-level damage (missing, truncated, wrong kind)
raises :class:`~mghdata.errors.BadInputError` like every other command.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from mghdata.errors import BadInputError, damaged_input
from mghdata.lerobot.bridge import IMAGE_KEY, NOT_A_FLIGHT_LOG, quad_features
from mghdata.lerobot.folder import LeRobotFolder
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import (
    RECORDING_METADATA,
    TOPIC_ACTION,
    TOPIC_CAMERA,
    TOPIC_DETECTION,
    TOPIC_EPISODE,
    TOPIC_STATE,
)

QUAD_SOURCES = ("sim", "tello", "mavlink")
CUT_SHORT = ("link_lost", "vehicle_error", "interrupted")
"""Outcomes of an episode that may end on an action whose observation never came."""
"""Recording sources whose logs carry the quadcopter's camera, state, action and detection topics."""


def validate(path: str | Path) -> list[str]:
    return validate_dataset(path) if Path(path).is_dir() else validate_log(path)


def validate_log(path: str | Path) -> list[str]:
    """Checks of an mghdata flight log; a foreign MCAP passes if it reads end to end."""
    reader = FlightLogReader(path)
    problems: list[str] = []
    per_episode: dict[int, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    events: dict[int, list[str]] = defaultdict(list)
    cut_short: set[int] = set()
    last_time: dict[str, int] = {}
    first_image = None
    with damaged_input(reader.path, NOT_A_FLIGHT_LOG):  # a message without the fields of its topic
        for msg in reader.messages():
            if msg.log_time_ns < last_time.get(msg.topic, -1):
                problems.append(f"{msg.topic}: log time goes backwards at {msg.log_time_ns} ns")
            last_time[msg.topic] = msg.log_time_ns
            if msg.topic == TOPIC_CAMERA and first_image is None:
                first_image = msg
            elif msg.topic == TOPIC_EPISODE:
                body = msg.json()
                events[int(body["episode"])].append(str(body["event"]))
                if body["event"] == "end" and body.get("outcome") in CUT_SHORT:
                    cut_short.add(int(body["episode"]))
            elif msg.topic in (TOPIC_STATE, TOPIC_ACTION, TOPIC_DETECTION):
                body = msg.json()
                per_episode[int(body["episode"])][msg.topic].append(body["step"])
    if RECORDING_METADATA not in reader.metadata:
        if not per_episode:
            return problems  # not one of our logs: readable end to end is all we ask
        problems.append(f"no {RECORDING_METADATA} metadata record")
    if reader.recording().get("source", "sim") not in QUAD_SOURCES:
        # Coverage and tactical logs have their own topics; the episode bracket is what they share.
        for episode, names in sorted(events.items()):
            if names[:1] != ["start"] or "end" not in names:
                problems.append(f"episode {episode}: no start and end events (interrupted?)")
        return problems
    for topic, what in ((TOPIC_CAMERA, "camera"), (TOPIC_STATE, "state"), (TOPIC_ACTION, "action")):
        if topic not in last_time:
            problems.append(f"no {what} topic {topic}")
    if first_image is not None:
        try:
            first_image.image()
        except (ValueError, BadInputError):
            problems.append(f"{TOPIC_CAMERA}: the first frame does not decode")
    for episode, topics in sorted(per_episode.items()):
        states, actions, labels = (topics[t] for t in (TOPIC_STATE, TOPIC_ACTION, TOPIC_DETECTION))
        if events[episode][:1] != ["start"]:
            problems.append(f"episode {episode}: no start event")
        if "end" not in events[episode]:
            problems.append(f"episode {episode}: no end event (interrupted?)")
        if states != list(range(len(states))):
            problems.append(f"episode {episode}: state steps are not 0..{len(states) - 1} in order")
        if len(labels) != len(states):
            problems.append(f"episode {episode}: {len(states)} states but {len(labels)} target labels")
        expected = {max(len(states) - 1, 0)} | ({len(states)} if episode in cut_short else set())
        if len(actions) not in expected:
            problems.append(f"episode {episode}: {len(states)} observations but {len(actions)} actions "
                            f"(expected {' or '.join(map(str, sorted(expected)))})")
    return problems


def validate_dataset(path: str | Path) -> list[str]:
    """Checks of a LeRobot dataset; a QuadRoom dataset also gets its training-view invariants."""
    import pyarrow.parquet as pq

    folder = LeRobotFolder(path)
    problems = [f"missing file {p.relative_to(folder.root)}" for p in folder.missing_files()]
    if problems:
        return problems
    lengths = folder.episode_lengths()
    if sum(lengths.values()) != folder.info.get("total_frames", sum(lengths.values())):
        problems.append(f"info.json says {folder.info['total_frames']} frames, episodes sum to {sum(lengths.values())}")
    files = folder.data_files()
    rows: dict[int, int] = defaultdict(int)
    for f in files:
        try:
            table = pq.read_table(f, columns=["episode_index"]).to_pydict()
        except Exception as exc:  # pyarrow's errors on damaged parquet vary by version
            problems.append(f"unreadable {f.relative_to(folder.root)} ({exc.__class__.__name__})")
            continue
        for e in table["episode_index"]:
            rows[e] += 1
    for episode, length in sorted(lengths.items()):
        if not problems and rows.get(episode, 0) != length:
            problems.append(f"episode {episode}: metadata says {length} frames, data has {rows.get(episode, 0)}")
    if problems or IMAGE_KEY not in folder.features or "observation.achieved_goal" not in folder.features:
        return problems
    expected = quad_features(folder.features[IMAGE_KEY]["shape"][0], folder.features["action"]["shape"][0])
    for key, spec in expected.items():
        got = folder.features.get(key)
        if got is None or got["dtype"] != spec["dtype"] or list(got["shape"]) != list(spec["shape"]):
            problems.append(f"feature {key}: expected {spec['dtype']} {list(spec['shape'])}, found "
                            f"{'nothing' if got is None else got['dtype'] + ' ' + str(list(got['shape']))}")
    if problems:
        return problems
    for episode in folder.iter_episodes():
        a = episode.arrays
        done = a["next.done"].reshape(-1).astype(bool)
        if done[:-2].any():
            problems.append(f"episode {episode.index}: next.done before the end")
        if np.any(a["action"][-1] != 0):
            problems.append(f"episode {episode.index}: the terminal frame's action is not zero")
        reward = a["next.reward"].reshape(-1)
        if np.any((reward != 0) & (reward != 1)):
            problems.append(f"episode {episode.index}: rewards other than 0 and 1")
        if np.any(reward != a["next.success"].reshape(-1)):
            problems.append(f"episode {episode.index}: next.reward disagrees with next.success")
    return problems
