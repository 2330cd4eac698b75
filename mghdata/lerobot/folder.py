"""Reading LeRobot datasets from disk, ours or a third party's, codebase v2.x or v3.0.

Version 3.0 (what lerobot 0.4.4 writes) is read through ``lerobot`` itself.
lerobot 0.4.4 refuses older layouts, yet most datasets on the hub are v2.1, so
those are read here straight from their documented layout: ``meta/info.json``,
``meta/episodes.jsonl``, one parquet file and one video per episode.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mghdata.errors import BadInputError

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
        try:
            self.info = json.loads(info_path.read_text())
            self.version = str(self.info["codebase_version"])
            self.features: dict[str, dict] = self.info["features"]
            self.fps = float(self.info["fps"])
        except (ValueError, KeyError, TypeError) as exc:
            raise BadInputError(f"corrupt meta/info.json ({exc.__class__.__name__}: {exc})", info_path) from None
        if not (self.version.startswith("v2") or self.version.startswith("v3")):
            raise BadInputError(f"unsupported LeRobot codebase version {self.version}", info_path)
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
        try:
            if self.is_v3:
                import pyarrow.parquet as pq

                files = sorted((meta / "episodes").rglob("*.parquet"))
                if not files:
                    raise BadInputError("has no episode metadata (meta/episodes/*.parquet)", self.root)
                rows: list[dict] = []
                for f in files:
                    rows.extend(pq.read_table(f).to_pylist())
                return rows
            path = meta / "episodes.jsonl"
            if not path.exists():
                raise BadInputError("has no episode metadata", path)
            return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        except (ValueError, OSError) as exc:
            raise BadInputError(f"corrupt episode metadata ({exc.__class__.__name__})", meta) from None

    def _data_file(self, episode: dict) -> Path:
        if self.is_v3:
            return self.root / self.info["data_path"].format(
                chunk_index=episode["data/chunk_index"], file_index=episode["data/file_index"])
        chunk = episode["episode_index"] // int(self.info.get("chunks_size", 1000))
        return self.root / self.info["data_path"].format(episode_chunk=chunk, episode_index=episode["episode_index"])

    def _video_file(self, episode: dict, key: str) -> Path:
        if self.is_v3:
            return self.root / self.info["video_path"].format(
                video_key=key, chunk_index=episode[f"videos/{key}/chunk_index"],
                file_index=episode[f"videos/{key}/file_index"])
        chunk = episode["episode_index"] // int(self.info.get("chunks_size", 1000))
        return self.root / self.info["video_path"].format(
            episode_chunk=chunk, video_key=key, episode_index=episode["episode_index"])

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
        import datasets
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        datasets.disable_progress_bars()
        repo_id = self.info.get("repo_id") or f"local/{self.root.name}"
        try:
            ds = LeRobotDataset(repo_id, root=self.root, video_backend="pyav")
        except Exception as exc:  # lerobot raises many kinds on damaged folders
            raise BadInputError(f"lerobot cannot open it ({exc.__class__.__name__}: {exc})", self.root) from None
        raw = ds.hf_dataset.with_format(None)
        tasks = list(ds.meta.tasks.index)
        for episode in selected:
            start, stop = int(episode["dataset_from_index"]), int(episode["dataset_to_index"])
            rows = raw[start:stop]
            arrays = {k: np.asarray(rows[k], dtype=_np_dtype(self.features[k])) for k in self.numeric_keys}
            images: dict[str, list[np.ndarray]] = {}
            for key in self.image_keys:
                if self.features[key]["dtype"] == "image":
                    images[key] = [np.asarray(img.convert("RGB")) for img in rows[key]]
                else:
                    images[key] = [_chw_to_rgb(ds[i][key]) for i in range(start, stop)]
            task_index = rows["task_index"][0] if rows["task_index"] else 0
            yield LeRobotEpisode(int(episode["episode_index"]), tasks[task_index] if tasks else "",
                                 np.asarray(rows["timestamp"], np.float64), arrays, images)

    def _iter_v2(self, selected: list[dict]) -> Iterator[LeRobotEpisode]:
        import pyarrow.parquet as pq

        for episode in selected:
            path = self._data_file(episode)
            try:
                table = pq.read_table(path).to_pydict()
            except Exception as exc:  # pyarrow's errors on damaged parquet vary by version
                raise BadInputError(f"unreadable parquet ({exc.__class__.__name__})", path) from None
            arrays = {k: np.asarray(table[k], dtype=_np_dtype(self.features[k]))
                      for k in self.numeric_keys if k in table}
            images = {}
            for key in self.image_keys:
                if self.features[key]["dtype"] == "video":
                    images[key] = decode_video(self._video_file(episode, key))[: len(table["timestamp"])]
                else:
                    images[key] = [_decode_png(cell) for cell in table[key]]
            tasks = episode.get("tasks") or [""]
            yield LeRobotEpisode(int(episode["episode_index"]), tasks[0],
                                 np.asarray(table["timestamp"], np.float64), arrays, images)


def _np_dtype(feature: dict) -> np.dtype:
    return np.dtype(feature["dtype"])


def _chw_to_rgb(tensor: object) -> np.ndarray:
    array = np.asarray(tensor)
    return np.clip(np.round(array.transpose(1, 2, 0) * 255), 0, 255).astype(np.uint8)


def _decode_png(cell: dict) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_video(path: Path) -> list[np.ndarray]:
    """Every frame of a video file as RGB, decoded with PyAV (no system FFmpeg needed)."""
    import av

    try:
        with av.open(str(path)) as container:
            return [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    except (av.error.FFmpegError, OSError) as exc:
        raise BadInputError(f"undecodable video ({exc.__class__.__name__})", path) from None
