"""The paper's RQ3 (Figures 5 and 6): world models trained on subsets of growing size, scored on held-out data."""

from __future__ import annotations

import json
from pathlib import Path

from dataset_tools.split import split
from dataset_tools.subsample import subsample
from eval.homography import HomographyScorer
from eval.world_model import evaluate, references, score_run
from eval.world_model_report import write_report
from mghdata.errors import BadArgumentError
from mghdata.lerobot.transitions import load_transitions
from mghdata.outputs import check_output, remove_path
from train.gan import GanConfig, train
from train.world_model import WorldModel


def study(dataset: str | Path, out: str | Path, sizes: list[int], val: str | Path | None = None, epochs: int = 20,
          models: tuple[str, ...] = ("gan", "mse"), pairs: int = 500, seed: int = 0, overwrite: bool = False,
          progress: bool = True) -> dict:
    """The paper's RQ3 (Figures 5 and 6): train each model on each subset size, score on held-out data."""
    if not sizes or min(sizes) <= 0:
        raise BadArgumentError("--study needs positive sizes, e.g. 2000,5000,8000,10000")
    out = Path(out)
    remove_path(check_output(out, overwrite))
    work = out / "work"
    if val is None:
        split(dataset, work / "split", val_fraction=0.15, seed=seed)
        train_set, val = work / "split" / "train", work / "split" / "val"
    else:
        train_set = Path(dataset)
    data = load_transitions(val)
    scorer = HomographyScorer()
    rows, examples = [], {}
    for size in sizes:
        subset = work / f"data-{size}"
        drawn = subsample(train_set, subset, samples=size, seed=seed)
        for kind in models:
            run = train(GanConfig(dataset=str(subset), output=str(work / f"{kind}-{size}"), model=kind,
                                  epochs=epochs, seed=seed), progress=progress)
            score_run(run)
            result = evaluate(WorldModel.load(run), data, pairs, scorer=scorer)
            rows.append({"size": size, "samples": drawn["samples"], **result["figures"]})
            examples[f"{kind} {size}"] = result["examples"]
    metrics = {"dataset": str(dataset), "validation": str(val), "epochs": epochs,
               "references": references(data, pairs, scorer=scorer), "rows": rows}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    write_report(out, "RQ3: world-model fidelity by training-set size", metrics, examples)
    return metrics
