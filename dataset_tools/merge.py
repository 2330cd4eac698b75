"""``merge``: several datasets with the same features into one."""

from __future__ import annotations

from pathlib import Path

from dataset_tools._lerobot import open_lerobot
from mghdata.errors import BadArgumentError
from mghdata.outputs import check_output, staged_output


def merge(roots: list[str | Path], out: str | Path, overwrite: bool = False) -> dict:
    from lerobot.datasets.dataset_tools import merge_datasets

    if len(roots) < 2:
        raise BadArgumentError("merge needs at least two datasets")
    check_output(out, overwrite, inputs=roots)  # before the datasets are read, not after
    datasets = [open_lerobot(r) for r in roots]
    first = datasets[0]
    for root, ds in zip(roots[1:], datasets[1:]):
        if ds.meta.features != first.meta.features or ds.meta.fps != first.meta.fps:
            raise BadArgumentError(f"{root}: its features or fps differ from {roots[0]}'s; only alike datasets merge")
    with staged_output(out, overwrite, inputs=roots) as staging:
        merge_datasets(datasets, output_repo_id=f"mghdata/{Path(out).name}", output_dir=staging)
    return {"episodes": sum(d.meta.total_episodes for d in datasets),
            "frames": sum(d.meta.total_frames for d in datasets), "path": str(out)}
