"""Opening a v3.0 dataset through lerobot, for the edits lerobot's own dataset tools perform."""

from __future__ import annotations

from pathlib import Path

from mghdata.errors import BadInputError
from mghdata.lerobot.folder import LeRobotFolder


def open_lerobot(root: str | Path):
    """A ``LeRobotDataset`` for ``root``, after our own checks give any damage a clear name."""
    folder = LeRobotFolder(root)
    if not folder.is_v3:
        raise BadInputError(
            f"is LeRobot {folder.version}; this edit needs v3.0 (convert it with "
            "`mghdata convert DATASET --to mcap` and back)", folder.root)
    return folder.open_lerobot()


def transitions_per_episode(dataset) -> dict[int, int]:
    """Samples (transitions) of each episode: its frames less the terminal observation."""
    return {int(e["episode_index"]): int(e["length"]) - 1 for e in dataset.meta.episodes}
