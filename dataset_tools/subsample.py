"""``subsample``: N samples by whole episodes, seeded (the paper's 2K/5K/8K/10K datasets)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataset_tools._lerobot import open_lerobot, transitions_per_episode
from mghdata.errors import BadArgumentError
from mghdata.outputs import check_output, staged_output


def choose_episodes(lengths: dict[int, int], samples: int, seed: int) -> list[int]:
    """Episodes in seeded random order, kept while they fit in ``samples``; sorted."""
    rng = np.random.default_rng(seed)
    chosen, total = [], 0
    for episode in rng.permutation(sorted(lengths)):
        if total + lengths[int(episode)] <= samples:
            chosen.append(int(episode))
            total += lengths[int(episode)]
    return sorted(chosen)


def subsample(root: str | Path, out: str | Path, samples: int, seed: int = 0, overwrite: bool = False) -> dict:
    from lerobot.datasets.dataset_tools import delete_episodes

    if samples <= 0:
        raise BadArgumentError(f"--samples must be positive, got {samples}")
    check_output(out, overwrite, inputs=[root])  # before the dataset is read, not after
    dataset = open_lerobot(root)
    lengths = transitions_per_episode(dataset)
    available = sum(lengths.values())
    if samples > available:
        raise BadArgumentError(f"{root}: asked for {samples} samples but the dataset has {available}")
    keep = choose_episodes(lengths, samples, seed)
    if not keep:
        raise BadArgumentError(f"{root}: no episode is as short as {samples} samples")
    drop = [e for e in lengths if e not in keep]
    with staged_output(out, overwrite, inputs=[root]) as staging:
        if drop:
            delete_episodes(dataset, drop, output_dir=staging, repo_id=f"mghdata/{Path(out).name}")
        else:
            import shutil

            shutil.copytree(dataset.root, staging)
    return {"episodes": len(keep), "samples": sum(lengths[e] for e in keep), "path": str(out)}
