"""The LeRobot bridge: flight logs to training datasets and back, through ``lerobot`` itself.

The training view (DESIGN.md): one frame per control step, resampled to the
control rate. Frame ``k`` holds the observation at tick ``k`` (the latest camera
frame, resized, the IMU state, the target label as ``observation.achieved_goal``),
the action taken there, and the labels of what followed (``next.reward``,
``next.done`` for termination by success or collision, ``next.success``). The
last frame of each episode is the terminal observation: its action is zeros and
it starts no transition, so frame ``k + 1`` is always the next state of frame ``k``.

A tactical log (``source: tactical``) converts to its own view, one LeRobot episode per logged
episode and agent (see :func:`tactical_to_lerobot`).
"""

from __future__ import annotations

import os
import queue
import threading
import warnings
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from rich.progress import Progress

from mghdata.errors import BadArgumentError, BadInputError, damaged_input
from mghdata.lerobot.folder import LeRobotEpisode, LeRobotFolder
from mghdata.log.reader import FlightLogReader, decode_image
from mghdata.log.schemas import (
    RECORDING_METADATA,
    TOPIC_ACTION,
    TOPIC_CAMERA,
    TOPIC_DETECTION,
    TOPIC_EPISODE,
    TOPIC_STATE,
)
from mghdata.log.writer import FlightLogWriter
from mghdata.outputs import check_output, staged_output
from mghdata.quadroom.target import DESIRED_GOAL, goal_reached
from mghdata.vehicles.base import ACTION_NAMES, STATE_NAMES

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# lerobot's statistics histogram our boolean features and warn about it on every episode.
warnings.filterwarnings("ignore", message="Converting input from bool", category=RuntimeWarning)

TASK = "Fly to the target on the far wall; centre it and fill the frame height with it."
GOAL_NAMES = ["visible", "cx", "cy", "size"]
IMAGE_KEY = "observation.image"
NOT_A_FLIGHT_LOG = "is not a flight log of the form mghdata writes"
"""What a log whose messages or metadata lack the fields (or the types) this bridge reads is, in an error."""


def quad_features(image_size: int, action_dim: int = 4) -> dict:
    """The LeRobot feature spec of a QuadRoom training dataset."""
    return {
        IMAGE_KEY: {"dtype": "image", "shape": (image_size, image_size, 3),
                    "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (6,), "names": list(STATE_NAMES)},
        "observation.achieved_goal": {"dtype": "float32", "shape": (4,), "names": GOAL_NAMES},
        "observation.desired_goal": {"dtype": "float32", "shape": (4,), "names": GOAL_NAMES},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": list(ACTION_NAMES[:action_dim])},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }


@dataclass
class EpisodeSteps:
    """One episode of a log, gathered per control tick."""

    index: int
    jpegs: list[bytes] = field(default_factory=list)  # latest frame at each tick
    states: list[list[float]] = field(default_factory=list)
    goals: list[list[float]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    outcome: str = "interrupted"


def iter_log_episodes(reader: FlightLogReader) -> Iterator[EpisodeSteps]:
    """Group a log's messages into episodes of ticks (streams; one episode in memory); a message without the
    fields it should have is one :class:`BadInputError` naming the log."""
    with damaged_input(reader.path, NOT_A_FLIGHT_LOG):
        yield from _log_episodes(reader)


def _log_episodes(reader: FlightLogReader) -> Iterator[EpisodeSteps]:
    topics = (TOPIC_CAMERA, TOPIC_STATE, TOPIC_DETECTION, TOPIC_ACTION, TOPIC_EPISODE)
    current: EpisodeSteps | None = None
    latest_jpeg: bytes | None = None
    for msg in reader.messages(topics):
        if msg.topic == TOPIC_CAMERA:
            latest_jpeg = msg.image_bytes()
            continue
        body = msg.json()
        if msg.topic == TOPIC_EPISODE:
            if body["event"] == "start":
                current = EpisodeSteps(body["episode"])
            elif current is not None:
                current.outcome = body.get("outcome", "interrupted")
                yield current
                current = None
            continue
        if current is None or body.get("episode") != current.index:
            continue
        if msg.topic == TOPIC_STATE:
            if latest_jpeg is None:
                raise BadInputError(f"episode {current.index} has a state before any camera frame", reader.path)
            current.jpegs.append(latest_jpeg)
            current.states.append(body["velocity"] + body["acceleration"])
        elif msg.topic == TOPIC_DETECTION:
            label = [1.0, *body["center"], body["size"]] if body["visible"] else [0.0, 0.0, 0.0, 0.0]
            current.goals.append(label)
            current.rewards.append(float(body["reward"]))
            current.successes.append(bool(body["success"]))
        elif msg.topic == TOPIC_ACTION:
            current.actions.append(body["values"])
    if current is not None:  # the log ended inside an episode (interrupted recording)
        yield current


def _check_log(reader: FlightLogReader) -> dict:
    recording = reader.recording()
    counts: dict[str, int] = {}
    for msg in reader.messages((TOPIC_CAMERA, TOPIC_STATE, TOPIC_ACTION)):
        counts[msg.topic] = counts.get(msg.topic, 0) + 1
        if len(counts) == 3:
            break
    for topic, what in ((TOPIC_CAMERA, "camera"), (TOPIC_STATE, "vehicle state"), (TOPIC_ACTION, "action")):
        if topic not in counts:
            raise BadInputError(f"has no {what} topic {topic}; is it an mghdata flight log?", reader.path)
    return recording


@dataclass
class ConversionSummary:
    path: Path
    episodes: int
    frames: int
    skipped_episodes: int


def _decode_resize(jpeg: bytes, size: int) -> np.ndarray:
    return cv2.resize(decode_image(jpeg), (size, size), interpolation=cv2.INTER_AREA)


def _prepared_episodes(reader: FlightLogReader, image_size: int, workers: int
                       ) -> Iterator[tuple[EpisodeSteps, list[np.ndarray]] | BaseException]:
    """Read and decode episodes on a background thread so lerobot's writing overlaps them."""
    out: queue.Queue = queue.Queue(maxsize=3)
    stop = threading.Event()

    def produce() -> None:
        try:
            with ThreadPoolExecutor(workers) as pool:
                for episode in iter_log_episodes(reader):
                    if stop.is_set():
                        return
                    images = list(pool.map(lambda j: _decode_resize(j, image_size), episode.jpegs))
                    out.put((episode, images))
        except BaseException as exc:  # handed to the consumer, which re-raises it
            out.put(exc)
        out.put(None)

    thread = threading.Thread(target=produce, daemon=True)
    thread.start()
    try:
        while (item := out.get()) is not None:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while thread.is_alive():
            try:
                out.get(timeout=0.1)
            except queue.Empty:
                pass


@contextmanager
def _lerobot_writing() -> Iterator[None]:
    """Quiet, faster dataset writing through ``lerobot``, for the length of one conversion.

    lerobot 0.4's ``save_episode`` embeds image bytes with a row-by-row ``datasets`` map that
    rebuilds the feature schema for every frame (~2.5 ms a frame: two thirds of a tactical
    conversion's time). Embedding is per row, so a batched map writes the same table; it is
    swapped in here and put back afterwards. Its ``write_image`` prints a failed write (a full disk) and goes
    on without the frame; the one swapped in raises, so the conversion stops there and its staging goes.
    """
    import datasets
    import lerobot.datasets.lerobot_dataset as writer
    from datasets.table import embed_table_storage
    from lerobot.datasets.image_writer import image_array_to_pil_image

    def embed_batched(dataset: datasets.Dataset) -> datasets.Dataset:
        fmt = dataset.format
        return dataset.with_format("arrow").map(embed_table_storage, batched=True).with_format(**fmt)

    def write_image_or_raise(image: object, fpath: Path, compress_level: int = 1) -> None:
        picture = image_array_to_pil_image(image) if isinstance(image, np.ndarray) else image
        picture.save(fpath, compress_level=compress_level)

    datasets.disable_progress_bars()
    row_by_row, writer.embed_images = writer.embed_images, embed_batched
    printing, writer.write_image = writer.write_image, write_image_or_raise
    try:
        yield
    finally:
        writer.embed_images = row_by_row
        writer.write_image = printing


def _remove_empty_dirs(path: Path) -> None:
    """lerobot leaves its emptied image staging folders behind."""
    if path.is_dir():
        for sub in sorted(path.rglob("*"), reverse=True):
            if sub.is_dir() and not any(sub.iterdir()):
                sub.rmdir()
        if not any(path.iterdir()):
            path.rmdir()


def _write_dataset(out: Path, overwrite: bool, progress: bool, source: Path, episodes: Iterable[list[dict] | None],
                   **create: object) -> ConversionSummary:
    """Write each episode's frames (``None``: an episode too short to keep) through ``lerobot`` into a dataset
    staged beside ``out`` and moved into place only when complete; ``create`` goes to ``LeRobotDataset.create``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    written = frames = skipped = 0
    with (staged_output(out, overwrite, inputs=[source]) as staging, _lerobot_writing(),
          Progress(disable=not progress) as bar):
        task = bar.add_task("converting episodes", total=None)
        dataset = LeRobotDataset.create(root=staging, use_videos=False, **create)
        try:
            for episode in episodes:
                if episode is None:
                    skipped += 1
                    continue
                for frame in episode:
                    dataset.add_frame(frame)
                dataset.save_episode()
                written += 1
                frames += len(episode)
                bar.advance(task)
            if written == 0:
                raise BadInputError("has no complete episode to convert", source)
            dataset.finalize()
        except BaseException:
            _abandon(dataset)
            raise
        _remove_empty_dirs(staging / "images")
    return ConversionSummary(out, written, frames, skipped)


def _abandon(dataset: object) -> None:
    """Let go of a half-written ``LeRobotDataset`` without writing to it again: lerobot's destructors flush the
    episode metadata still buffered (making its folders anew), which must not happen after the staging is gone."""
    if getattr(dataset, "image_writer", None) is not None:
        dataset.stop_image_writer()  # its threads write the images still queued: done before the staging goes
    meta = getattr(dataset, "meta", None)
    if meta is not None and hasattr(meta, "metadata_buffer"):
        meta.metadata_buffer.clear()
    for owner in (dataset, meta):
        writer = getattr(owner, "writer", None)
        if writer is not None:
            owner.writer = None
            try:
                writer.close()
            except Exception:  # a full disk fails the close too; the staging goes anyway
                pass


def mcap_to_lerobot(log_path: str | Path, out: str | Path, image_size: int = 64, repo_id: str | None = None,
                    overwrite: bool = False, progress: bool = True, workers: int = 1,
                    image_writer_threads: int = 0) -> ConversionSummary:
    """Convert a flight log to a LeRobot dataset at ``out`` (written whole or not at all)."""
    if not 8 <= image_size <= 1024:
        raise BadArgumentError(f"--image-size must be between 8 and 1024, got {image_size}")
    check_output(out, overwrite, inputs=[log_path])  # before the log is read, not after
    reader = FlightLogReader(log_path)
    if reader.recording().get("source") == "tactical":
        return tactical_to_lerobot(reader, out, repo_id=repo_id, overwrite=overwrite, progress=progress)
    recording = _check_log(reader)
    with damaged_input(reader.path, f"{NOT_A_FLIGHT_LOG} (its {RECORDING_METADATA} metadata)"):
        action_dim = len(_strings(recording.get("action_names", ACTION_NAMES)))
        desired = _vector(recording.get("desired_goal", DESIRED_GOAL), len(GOAL_NAMES))
        fps = round(float(recording.get("control_rate_hz", 5)))
        if not 1 <= fps <= 1000 or action_dim < 1:
            raise ValueError(f"control_rate_hz {fps}, {action_dim} actions")
        robot_type = str(recording.get("vehicle", "quadcopter"))

    def episodes() -> Iterator[list[dict] | None]:
        with damaged_input(reader.path, NOT_A_FLIGHT_LOG):
            for episode, images in _prepared_episodes(reader, image_size, workers):
                n = min(len(episode.actions), len(episode.states) - 1, len(episode.goals) - 1)
                if n < 1:
                    yield None
                    continue
                terminated = episode.outcome in ("success", "collision")
                yield [{
                    IMAGE_KEY: images[k],
                    "observation.state": _vector(episode.states[k], len(STATE_NAMES)),
                    "observation.achieved_goal": _vector(episode.goals[k], len(GOAL_NAMES)),
                    "observation.desired_goal": desired,
                    "action": np.zeros(action_dim, np.float32) if k == n else _vector(episode.actions[k], action_dim),
                    "next.reward": _vector([0.0 if k == n else episode.rewards[k + 1]], 1),
                    "next.done": np.array([terminated and k >= n - 1]),
                    "next.success": np.array([False if k == n else bool(episode.successes[k + 1])]),
                    "task": TASK,
                } for k in range(n + 1)]

    out = Path(out)
    return _write_dataset(out, overwrite, progress, reader.path, episodes(), repo_id=repo_id or f"mghdata/{out.name}",
                          fps=fps, features=quad_features(image_size, action_dim), robot_type=robot_type,
                          image_writer_threads=image_writer_threads)


def _vector(values: object, size: int) -> np.ndarray:
    """``values`` as a float32 vector of ``size`` numbers, or a ``ValueError`` saying what it is."""
    array = np.asarray(values, np.float32)
    if array.shape != (size,):
        raise ValueError(f"expected {size} numbers, got {str(values)[:40]}")
    return array


def _strings(values: object) -> list[str]:
    if not isinstance(values, list | tuple) or not all(isinstance(v, str) for v in values):
        raise TypeError(f"expected a list of names, got {str(values)[:40]}")
    return values


def tactical_to_lerobot(log: str | Path | FlightLogReader, out: str | Path, repo_id: str | None = None,
                        overwrite: bool = False, progress: bool = True) -> ConversionSummary:
    """A tactical log as a LeRobot dataset for behaviour cloning: one episode per (logged episode, agent).

    Frame ``k`` of an agent's episode: ``observation.state`` (its own observation at step k,
    float32), ``action`` (its manoeuvre, float32 (3,) in [-1, 1]), ``action.tactical`` (one id
    per group: self, fire, message; int64 (3,)), ``action.mask`` (the valid tactical actions at
    step k, bool, the three group masks concatenated; the names say which entry is which),
    ``next.reward`` (its reward for the step), ``next.done`` (the episode ended by the rules, not
    by the horizon), and ``agent_index`` / ``log_episode`` to find the agents of one engagement.
    As for the quadcopter, the last frame is the terminal observation: no-op action, reward 0.
    """
    from mghdata.log.schemas import TOPIC_TACTICAL_OBSERVATION, TOPIC_TACTICAL_REWARD
    from mghdata.tactical.log import TERMINAL_OUTCOMES, check_tactical_log, iter_tactical_episodes, tactical_features

    reader = log if isinstance(log, FlightLogReader) else FlightLogReader(log)
    recording = check_tactical_log(reader)
    with damaged_input(reader.path, f"{NOT_A_FLIGHT_LOG} (its {RECORDING_METADATA} metadata)"):
        features = tactical_features(recording)
        agents = _strings(recording["agents"])
        n_mask, n_obs = features["action.mask"]["shape"][0], features["observation.state"]["shape"][0]
        description = str(recording.get("scenario_description") or recording.get("scenario", "tactical"))
        fps = max(round(float(recording.get("control_rate_hz", 1))), 1)
        robot_type = str(recording.get("vehicle", "tactical-sim"))
    topics = (TOPIC_EPISODE, TOPIC_TACTICAL_OBSERVATION, TOPIC_ACTION, TOPIC_TACTICAL_REWARD)

    def frame(ep: object, a: int, k: int, n: int, terminated: bool, text: str) -> dict:
        agent, last = agents[a], k == n
        mask = np.asarray(ep.masks[agent][k], dtype=bool)
        if mask.shape != (n_mask,):
            raise BadInputError(f"episode {ep.index}, {agent}, step {k}: a mask of {mask.size} entries, "
                                f"the recording says {n_mask}", reader.path)
        act = None if last else ep.actions[agent][k]
        return {
            "observation.state": _vector(ep.observations[agent][k], n_obs),
            "action": np.zeros(3, np.float32) if last else _vector(act["manoeuvre"], 3),
            "action.tactical": np.zeros(3, np.int64) if last else _vector(act["tactical"], 3).astype(np.int64),
            "action.mask": mask,
            "next.reward": _vector([0.0 if last else ep.rewards[agent][k]["reward"]], 1),
            "next.done": np.array([terminated and k >= n - 1]),
            "agent_index": np.array([a], np.int64),
            "log_episode": np.array([ep.index], np.int64),
            "task": text,
        }

    def episodes() -> Iterator[list[dict] | None]:
        with damaged_input(reader.path, NOT_A_FLIGHT_LOG):
            for ep in iter_tactical_episodes(reader, topics):
                terminated = ep.outcome in TERMINAL_OUTCOMES
                for a, agent in enumerate(agents):
                    n = min(len(ep.actions.get(agent, [])), len(ep.rewards.get(agent, [])),
                            len(ep.observations.get(agent, [])) - 1, len(ep.masks.get(agent, [])) - 1)
                    text = f"{recording.get('scenario')}: fly {agent} ({description})"
                    yield [frame(ep, a, k, n, terminated, text) for k in range(n + 1)] if n >= 1 else None

    out = Path(out)
    return _write_dataset(out, overwrite, progress, reader.path, episodes(), repo_id=repo_id or f"mghdata/{out.name}",
                          fps=fps, features=features, robot_type=robot_type)


def _is_quad_dataset(folder: LeRobotFolder) -> bool:
    state = folder.features.get("observation.state", {})
    return "observation.achieved_goal" in folder.features and list(state.get("shape", [])) == [6]


def _names(feature: dict) -> list[str]:
    names = feature.get("names")
    if isinstance(names, dict):  # older datasets: {"motors": [...]}
        names = next(iter(names.values()), None)
    if isinstance(names, list) and names and isinstance(names[0], list):
        names = names[0]
    return [str(n) for n in names] if isinstance(names, list) else []


def lerobot_to_mcap(root: str | Path, out: str | Path, episodes: list[int] | None = None,
                    overwrite: bool = False, progress: bool = True) -> ConversionSummary:
    """Write a LeRobot dataset (ours or anyone's) as an MCAP log.

    Our own datasets come back on the flight-log topics, so they convert to LeRobot
    again; other datasets put each image feature on ``/<key>`` as
    ``foxglove.CompressedImage`` and each numeric feature on ``/<key>`` as ``mghdata.Vector``.
    """
    check_output(out, overwrite, inputs=[root])  # before the dataset is read, not after
    folder = LeRobotFolder(root)
    folder.check_files(episodes)
    ours = _is_quad_dataset(folder)
    recording = {"source": "lerobot", "dataset": str(folder.root), "codebase_version": folder.version,
                 "control_rate_hz": folder.fps, "features": folder.features,
                 "vehicle": folder.info.get("robot_type") or "unknown"}
    if ours:
        action_names = _names(folder.features["action"]) or list(ACTION_NAMES)
        recording.update(action_names=action_names, state_names=list(STATE_NAMES),
                         desired_goal=DESIRED_GOAL.tolist(), scenario="quadroom")
    out = Path(out)
    frame_ns = round(1e9 / folder.fps)
    count = frames = 0
    with staged_output(out, overwrite, inputs=[folder.root]) as staging, Progress(disable=not progress) as bar:
        task = bar.add_task("converting episodes", total=len(episodes or folder.episode_lengths()))
        with FlightLogWriter(staging, recording) as log:
            t0 = 1_000_000_000
            for episode in folder.iter_episodes(episodes):
                times = [t0 + round(float(ts) * 1e9) for ts in episode.timestamps]
                log.write_json(TOPIC_EPISODE, times[0], {"episode": episode.index, "event": "start",
                                                         "task": episode.task})
                if ours:
                    outcome = _write_quad_episode(log, episode, times, action_names)
                else:
                    outcome = "timeout"
                    _write_generic_episode(log, folder, episode, times)
                log.write_json(TOPIC_EPISODE, times[-1], {"episode": episode.index, "event": "end",
                                                          "outcome": outcome, "steps": len(episode) - 1})
                t0 = times[-1] + 10 * frame_ns
                count += 1
                frames += len(episode)
                bar.advance(task)
    return ConversionSummary(out, count, frames, 0)


def _write_quad_episode(log: FlightLogWriter, episode: LeRobotEpisode, times: list[int],
                        action_names: list[str]) -> str:
    a = episode.arrays
    rewards = a["next.reward"].reshape(-1)
    successes = a["next.success"].reshape(-1).astype(bool)
    dones = a["next.done"].reshape(-1).astype(bool)
    n = len(episode) - 1  # the last frame is the terminal observation
    for k, t in enumerate(times):
        log.write_image(t, episode.images[IMAGE_KEY][k], fmt="png")  # as lossless as the dataset
        state = a["observation.state"][k]
        log.write_json(TOPIC_STATE, t, {"episode": episode.index, "step": k, "velocity": state[:3].tolist(),
                                        "acceleration": state[3:6].tolist()})
        goal = a["observation.achieved_goal"][k]
        success = bool(successes[k - 1]) if k > 0 else bool(goal_reached(goal, DESIRED_GOAL))
        reward = float(rewards[k - 1]) if k > 0 else float(success)
        log.write_json(TOPIC_DETECTION, t, {
            "episode": episode.index, "step": k, "visible": bool(goal[0] > 0.5), "center": goal[1:3].tolist(),
            "size": float(goal[3]), "success": success, "reward": reward, "detector": "dataset"})
        if k < n:
            log.write_json(TOPIC_ACTION, t, {"episode": episode.index, "step": k, "names": action_names,
                                             "values": a["action"][k].tolist()})
    if n and successes[n - 1]:
        return "success"
    return "collision" if n and dones[n - 1] else "timeout"


def _write_generic_episode(log: FlightLogWriter, folder: LeRobotFolder, episode: LeRobotEpisode,
                           times: list[int]) -> None:
    names = {key: _names(folder.features[key]) for key in episode.arrays}
    formats = {key: "png" if folder.features[key]["dtype"] == "image" else "jpeg" for key in episode.images}
    for k, t in enumerate(times):
        for key, frames in episode.images.items():
            log.write_image(t, frames[k], topic=f"/{key}", frame_id=key, fmt=formats[key])
        for key, values in episode.arrays.items():
            row = np.asarray(values[k]).reshape(-1)
            log.write_json(f"/{key}", t, {"episode": episode.index, "step": k, "names": names[key],
                                          "values": row.astype(float).tolist()}, schema="mghdata.Vector")
