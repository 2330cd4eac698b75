"""Reading LeRobot datasets from disk, ours or a third party's, codebase v2.x or v3.0.

Version 3.0 (what lerobot 0.4.4 writes) is read through ``lerobot`` itself.
lerobot 0.4.4 refuses older layouts, yet most datasets on the hub are v2.1, so
those are read here straight from their documented layout: ``meta/info.json``,
``meta/episodes.jsonl``, one parquet file and one video per episode.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from numbers import Real
from pathlib import Path

import cv2
import numpy as np

from mghdata.errors import BadInputError, damaged_input, first_line

os.environ.setdefault("HF_HUB_OFFLINE", "1")

_NUMERIC = {"float32", "float64", "int64", "int32", "int16", "int8", "uint8", "bool"}
_BOOKKEEPING = {"timestamp", "frame_index", "episode_index", "index", "task_index"}


@dataclass
class LeRobotEpisode:
    index: int
    task: str
    timestamps: np.ndarray
    arrays: dict[str, np.ndarray]
    """Numeric features, one row per frame."""
    images: dict[str, list[np.ndarray]]
    """Image and video features as RGB uint8 frames."""

    def __len__(self) -> int:
        return len(self.timestamps)


class LeRobotFolder:
    """A LeRobot dataset folder: its metadata, a check of its files, and its episodes."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not self.root.exists():
            raise BadInputError("no such dataset folder", self.root)
        if not self.root.is_dir():
            raise BadInputError("is a file, expected a LeRobot dataset folder", self.root)
        if not info_path.exists():
            raise BadInputError("not a LeRobot dataset (no meta/info.json)", self.root)
        with damaged_input(info_path, "corrupt meta/info.json"):
            info = json.loads(info_path.read_text())
        self.info = _checked_info(info, info_path)
        self.version = self.info["codebase_version"]
        self.features: dict[str, dict] = self.info["features"]
        self.fps = float(self.info["fps"])
        if not (self.version.startswith("v2") or self.version.startswith("v3")):
            raise BadInputError(f"unsupported LeRobot codebase version {self.version[:20]!r}", info_path)
        self._episodes = self._read_episode_table()

    @property
    def is_v3(self) -> bool:
        return self.version.startswith("v3")

    @property
    def image_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f["dtype"] in ("image", "video")]

    @property
    def numeric_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f["dtype"] in _NUMERIC and k not in _BOOKKEEPING]

    def episode_lengths(self) -> dict[int, int]:
        return {e["episode_index"]: e["length"] for e in self._episodes}

    def tasks(self) -> list[str]:
        tasks = {t for e in self._episodes for t in (e.get("tasks") or [])}
        return sorted(tasks)

    def _read_episode_table(self) -> list[dict]:
        meta = self.root / "meta"
        if self.is_v3:
            import pyarrow.parquet as pq

            files = sorted((meta / "episodes").rglob("*.parquet"))
            if not files:
                raise BadInputError("has no episode metadata (meta/episodes/*.parquet)", self.root)
            rows: list[dict] = []
            for f in files:
                with damaged_input(f, "unreadable episode metadata"):
                    table = pq.read_table(f).to_pylist()
                rows.extend(_checked_episode(row, True, f) for row in table)
            return rows
        path = meta / "episodes.jsonl"
        if not path.exists():
            raise BadInputError("has no episode metadata", path)
        with damaged_input(path, "corrupt episode metadata"):
            table = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return [_checked_episode(row, False, path) for row in table]

    def _data_file(self, episode: dict) -> Path:
        with damaged_input(self.root / "meta", "has a data_path or episode row that names no file"):
            if self.is_v3:
                return self.root / self.info["data_path"].format(
                    chunk_index=episode["data/chunk_index"], file_index=episode["data/file_index"])
            chunk = episode["episode_index"] // int(self.info.get("chunks_size", 1000))
            return self.root / self.info["data_path"].format(episode_chunk=chunk,
                                                             episode_index=episode["episode_index"])

    def _video_file(self, episode: dict, key: str) -> Path:
        with damaged_input(self.root / "meta", "has a video_path or episode row that names no file"):
            if self.is_v3:
                return self.root / self.info["video_path"].format(
                    video_key=key, chunk_index=episode[f"videos/{key}/chunk_index"],
                    file_index=episode[f"videos/{key}/file_index"])
            chunk = episode["episode_index"] // int(self.info.get("chunks_size", 1000))
            return self.root / self.info["video_path"].format(
                episode_chunk=chunk, video_key=key, episode_index=episode["episode_index"])

    def data_files(self) -> list[Path]:
        """Every parquet file under ``data/``."""
        return sorted((self.root / "data").rglob("*.parquet"))

    def check_parquet(self) -> None:
        """Read the footer of every data file, so a truncated or foreign one is named here, not deep in lerobot."""
        import pyarrow.parquet as pq

        for path in self.data_files():
            with damaged_input(path, "unreadable parquet file"):
                pq.read_metadata(path)

    def open_lerobot(self) -> object:
        """This (v3.0) dataset as lerobot's ``LeRobotDataset``, after our own checks have named any damage; what
        lerobot still refuses is one line with the innermost reason (``datasets`` wraps it twice)."""
        import datasets
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        datasets.disable_progress_bars()
        self.check_files()
        self.check_parquet()
        try:
            with _quiet_datasets():
                return LeRobotDataset(self.info.get("repo_id") or f"local/{self.root.name}", root=self.root,
                                      video_backend="pyav")
        except Exception as exc:  # noqa: BLE001 - lerobot and datasets raise many kinds on damaged folders
            raise BadInputError(f"lerobot cannot open it ({first_line(_innermost(exc))})", self.root) from None

    def missing_files(self, episodes: list[int] | None = None) -> list[Path]:
        """Data and video files that the metadata lists but the folder lacks."""
        missing: list[Path] = []
        for episode in self._select(episodes):
            paths = [self._data_file(episode)]
            paths += [self._video_file(episode, k) for k, f in self.features.items() if f["dtype"] == "video"]
            missing.extend(p for p in paths if not p.exists() and p not in missing)
        return missing

    def available_episodes(self) -> list[int]:
        return [e["episode_index"] for e in self._episodes if not self.missing_files([e["episode_index"]])]

    def _select(self, episodes: list[int] | None) -> list[dict]:
        if episodes is None:
            return self._episodes
        by_index = {e["episode_index"]: e for e in self._episodes}
        unknown = [i for i in episodes if i not in by_index]
        if unknown:
            raise BadInputError(f"has no episode {unknown[0]} (it has {len(by_index)})", self.root)
        return [by_index[i] for i in episodes]

    def check_files(self, episodes: list[int] | None = None) -> None:
        missing = self.missing_files(episodes)
        if missing:
            hint = ""
            available = self.available_episodes()
            if available:
                shown = ",".join(map(str, available[:10])) + ("..." if len(available) > 10 else "")
                hint = f"; pass --episodes to use the {len(available)} complete ones ({shown})"
            raise BadInputError(f"{len(missing)} data/video file(s) missing, first {missing[0]}{hint}", self.root)

    def iter_episodes(self, episodes: list[int] | None = None) -> Iterator[LeRobotEpisode]:
        self.check_files(episodes)
        selected = self._select(episodes)
        if self.is_v3:
            yield from self._iter_v3(selected)
        else:
            yield from self._iter_v2(selected)

    def _iter_v3(self, selected: list[dict]) -> Iterator[LeRobotEpisode]:
        ds = self.open_lerobot()
        raw = ds.hf_dataset.with_format(None)
        tasks = list(ds.meta.tasks.index)
        for episode in selected:
            start, stop = int(episode["dataset_from_index"]), int(episode["dataset_to_index"])
            with damaged_input(self._data_file(episode), f"episode {episode['episode_index']} does not decode "
                               "as meta/info.json describes it"):
                rows = raw[start:stop]
                arrays = {k: np.asarray(rows[k], dtype=_np_dtype(self.features[k])) for k in self.numeric_keys}
                images: dict[str, list[np.ndarray]] = {}
                for key in self.image_keys:
                    if self.features[key]["dtype"] == "image":
                        images[key] = [np.asarray(img.convert("RGB")) for img in rows[key]]
                    else:
                        images[key] = [_chw_to_rgb(ds[i][key]) for i in range(start, stop)]
                task_index = rows["task_index"][0] if rows["task_index"] else 0
                task = tasks[task_index] if tasks else ""
                timestamps = np.asarray(rows["timestamp"], np.float64)
            yield LeRobotEpisode(int(episode["episode_index"]), task, timestamps, arrays, images)

    def _iter_v2(self, selected: list[dict]) -> Iterator[LeRobotEpisode]:
        import pyarrow.parquet as pq

        for episode in selected:
            path = self._data_file(episode)
            with damaged_input(path, "unreadable parquet file"):
                table = pq.read_table(path).to_pydict()
                arrays = {k: np.asarray(table[k], dtype=_np_dtype(self.features[k]))
                          for k in self.numeric_keys if k in table}
                timestamps = np.asarray(table["timestamp"], np.float64)
                images = {key: [_decode_png(cell) for cell in table[key]] for key in self.image_keys
                          if self.features[key]["dtype"] != "video"}
            for key in self.image_keys:
                if self.features[key]["dtype"] == "video":
                    images[key] = decode_video(self._video_file(episode, key))[: len(timestamps)]
            tasks = episode.get("tasks") or [""]
            yield LeRobotEpisode(int(episode["episode_index"]), tasks[0], timestamps, arrays, images)


def _checked_info(info: object, path: Path) -> dict:
    """``meta/info.json`` as far as this reader relies on it: a wrong type here is named by its field."""
    def need(ok: bool, field: str, expected: str) -> None:
        if not ok:
            raise BadInputError(f"corrupt meta/info.json: {field} must be {expected}", path)

    need(isinstance(info, dict), "the file", "a JSON object")
    need(isinstance(info.get("codebase_version"), str), "codebase_version", "a string such as \"v3.0\"")
    fps = info.get("fps")
    need(isinstance(fps, Real) and not isinstance(fps, bool) and 0 < fps < 1e6, "fps", "a positive number")
    need(isinstance(info.get("data_path"), str), "data_path", "a path template")
    need(isinstance(info.get("video_path", ""), str | None), "video_path", "a path template or null")
    need(isinstance(info.get("chunks_size", 1), int) and info.get("chunks_size", 1) > 0, "chunks_size",
         "a positive integer")
    features = info.get("features")
    need(isinstance(features, dict) and bool(features), "features", "a non-empty object")
    for name, spec in features.items():
        need(isinstance(spec, dict) and isinstance(spec.get("dtype"), str), f"features.{name}",
             "an object with a dtype")
        shape = spec.get("shape")
        need(isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape), f"features.{name}.shape",
             "a list of sizes")
        need(spec["dtype"] != "video" or isinstance(info.get("video_path"), str), "video_path",
             "a path template (there are video features)")
    return info


def _checked_episode(row: object, v3: bool, path: Path) -> dict:
    """One row of the episode table, with the fields the reader uses as integers."""
    keys = ("episode_index", "length") + (("data/chunk_index", "data/file_index", "dataset_from_index",
                                           "dataset_to_index") if v3 else ())
    if not isinstance(row, dict):
        raise BadInputError("corrupt episode metadata: a row is not an object", path)
    for key in keys:
        if not isinstance(row.get(key), int) or isinstance(row.get(key), bool) or row[key] < 0:
            raise BadInputError(f"corrupt episode metadata: episode {str(row.get('episode_index'))[:20]}'s {key} "
                                "is not a non-negative integer", path)
    tasks = row.get("tasks")
    if tasks is not None and not (isinstance(tasks, list) and all(isinstance(t, str) for t in tasks)):
        raise BadInputError(f"corrupt episode metadata: episode {row['episode_index']}'s tasks are not strings", path)
    return row


def _innermost(exc: BaseException) -> BaseException:
    """The first cause of a chain of wrapped exceptions (``DatasetGenerationError`` from ``ArrowInvalid``)."""
    for _ in range(8):
        inner = exc.__cause__ or exc.__context__
        if inner is None:
            break
        exc = inner
    return exc


@contextmanager
def _quiet_datasets() -> Iterator[None]:
    """``datasets`` logs a damaged file's error before raising it; we report it ourselves, in one line."""
    logger = logging.getLogger("datasets")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _np_dtype(feature: dict) -> np.dtype:
    return np.dtype(feature["dtype"])


def _chw_to_rgb(tensor: object) -> np.ndarray:
    array = np.asarray(tensor)
    return np.clip(np.round(array.transpose(1, 2, 0) * 255), 0, 255).astype(np.uint8)


def _decode_png(cell: dict) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR) if cell["bytes"] else None
    if image is None:
        raise ValueError("an image that does not decode")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_video(path: Path) -> list[np.ndarray]:
    """Every frame of a video file as RGB, decoded with PyAV (no system FFmpeg needed)."""
    import av

    try:
        with av.open(str(path)) as container:
            return [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    except (av.error.FFmpegError, OSError) as exc:
        raise BadInputError(f"undecodable video ({exc.__class__.__name__})", path) from None
