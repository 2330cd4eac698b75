"""``split``: train/validation by whole episodes, seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataset_tools._lerobot import open_lerobot
from mghdata.errors import BadArgumentError
from mghdata.outputs import check_output, staged_output


def split(root: str | Path, out: str | Path, val_fraction: float = 0.2, seed: int = 0,
          overwrite: bool = False) -> dict:
    """Write ``out/train`` and ``out/val``; every episode lands in exactly one."""
    from lerobot.datasets.dataset_tools import split_dataset

    if not 0 < val_fraction < 1:
        raise BadArgumentError(f"--val must be between 0 and 1, got {val_fraction}")
    check_output(out, overwrite, inputs=[root])  # before the dataset is read, not after
    dataset = open_lerobot(root)
    episodes = np.random.default_rng(seed).permutation(dataset.meta.total_episodes)
    n_val = max(1, round(val_fraction * len(episodes)))
    if n_val >= len(episodes):
        raise BadArgumentError(f"{root}: {len(episodes)} episode(s) are too few to split")
    splits = {"train": sorted(int(e) for e in episodes[n_val:]), "val": sorted(int(e) for e in episodes[:n_val])}
    with staged_output(out, overwrite, inputs=[root]) as staging:
        split_dataset(dataset, splits, output_dir=staging)
    return {name: len(eps) for name, eps in splits.items()} | {"path": str(out)}
