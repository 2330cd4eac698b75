"""``mghdata eval study``: the paper's RQ1 (Figure 3) and RQ2 (Figure 4) with our numbers.

RQ1: MGH trained with 2K, 5K, 8K and 10K expert samples (each with a world
model fitted on the same subset). RQ2: DDPG, DDPG-HER, DDPG-GAN and MGH on the
largest set (10K, or the largest of ``sizes``: 2K asks how the variants do
when expert data is scarce). Every run flies the same budget of real samples
and is evaluated on the same held-out (validation) seeds; curves are success
rate vs real samples, mean ± std over seeds. Each run's kept policy (its best
evaluation) then flies separate test seeds, so the table also says how good
the policy a user gets is. Subsets and world models come from a homography
study's work folder (``eval homography --study``: ``data-N`` and ``gan-N``)
when given, else they are made here the same way, for the sizes that still
have runs to do. Finished runs are reused, so an interrupted study resumes
where it stopped.
"""

from __future__ import annotations

import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from itertools import repeat
from pathlib import Path

import numpy as np

from dataset_tools.split import split
from dataset_tools.subsample import subsample
from eval.report import Column, LineChart, Report, Series, Table
from eval.world_model import score_run
from mghdata.errors import BadArgumentError
from train.gan import GanConfig
from train.gan import train as train_gan

RQ1_SIZES = (2000, 5000, 8000, 10000)
RQ2_VARIANTS = ("ddpg", "ddpg-her", "ddpg-gan", "mgh")
STUDY_FIELDS = ("dataset", "output", "variant", "world_model", "real_samples", "seed", "threads")
"""``MghConfig`` fields the study sets for each run; the CLI's ``--config`` leaves them alone."""


def plan(rq1: bool, rq2: bool, sizes: tuple[int, ...], seeds: int) -> list[tuple[str, int, int]]:
    """(variant, dataset size, seed) of every run, without repeats (MGH at the largest size serves both)."""
    if not (rq1 or rq2):
        raise BadArgumentError("choose --rq1, --rq2 or both")
    runs = [(v, max(sizes), s) for s in range(seeds) for v in RQ2_VARIANTS] if rq2 else []
    runs += [("mgh", size, s) for s in range(seeds) for size in sizes] if rq1 else []
    return list(dict.fromkeys(runs))


def _prepare(dataset: Path, work: Path, sizes: set[int], gan_epochs: int, seed: int) -> None:
    """``work/data-N`` and ``work/gan-N`` for each size, made only where missing."""
    source = work / "split" / "train"
    for size in sorted(sizes):
        subset, gan = work / f"data-{size}", work / f"gan-{size}"
        if not (subset / "meta").exists():
            if not (source / "meta").exists():
                split(dataset, work / "split", val_fraction=0.15, seed=seed)
            subsample(source, subset, samples=size, seed=seed)
        if not (gan / "fidelity.json").exists():  # unfinished: resume from its last epoch, if it has one
            resume = (gan / "checkpoints" / "trainer.pt").exists()
            train_gan(GanConfig(dataset=str(subset), output=str(gan), epochs=gan_epochs, seed=seed),
                      overwrite=not resume, resume=resume)
            score_run(gan)


def _finished(run: Path) -> bool:
    """Trained and its kept policy flown: all the report reads (so a run's JSON files alone count)."""
    return (run / "summary.json").exists() and (run / "test" / "metrics.json").exists()


def _one_run(cfg, test_episodes: int) -> str:
    """Train one run (unless trained), then fly its kept policy on the test seeds (unless flown)."""
    from eval.policy import eval_policy
    from train.mgh import train

    run = Path(cfg.output)
    if not (run / "summary.json").exists():
        train(cfg, overwrite=True, progress=False)
    if not (run / "test" / "metrics.json").exists():
        eval_policy(run, test_episodes, run / "test", max_steps=cfg.max_steps)
    return cfg.output


def study(dataset: str | Path, out: str | Path, rq1: bool = True, rq2: bool = True, seeds: int = 3,
          sizes: tuple[int, ...] = RQ1_SIZES, work: str | Path | None = None, real_samples: int = 10_000,
          gan_epochs: int = 20, jobs: int = 2, overrides: dict | None = None, test_episodes: int = 50) -> dict:
    """Run (or reuse) every run of the plan into ``out/runs``, then write the report into ``out``."""
    from train.mgh import MghConfig

    out = Path(out)
    work = Path(work) if work is not None else out / "work"
    runs = plan(rq1, rq2, tuple(sizes), seeds)
    todo = [(v, size, s) for v, size, s in runs if not _finished(out / "runs" / f"{v}-{size}-seed{s}")]
    _prepare(Path(dataset), work, {size for _, size, _ in todo}, gan_epochs, seed=0)
    threads = max(1, 2 // max(1, jobs))
    configs = [replace(MghConfig(dataset=str(work / f"data-{size}"), output=str(out / "runs" / f"{v}-{size}-seed{s}"),
                                 variant=v, world_model=str(work / f"gan-{size}"), real_samples=real_samples,
                                 seed=s, threads=threads), **(overrides or {})) for v, size, s in todo]
    if jobs > 1:
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            list(pool.map(_one_run, configs, repeat(test_episodes)))
    else:
        for cfg in configs:
            _one_run(cfg, test_episodes)
    metrics = summarise(out / "runs", rq1, rq2, tuple(sizes))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    write_report(metrics, out)
    return metrics


def _curves(run: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = [json.loads(line) for line in (run / "evals.jsonl").read_text().splitlines()]
    return np.array([r["real_samples"] for r in rows]), np.array([r["success_rate"] for r in rows])


def _group(runs: list[Path], label: str) -> dict:
    """Mean ± std curve over seeds (on the union grid of evaluation points) and the table row."""
    summaries = [json.loads((r / "summary.json").read_text()) for r in runs]
    curves = [_curves(r) for r in runs]
    grid = np.unique(np.concatenate([c[0] for c in curves]))
    values = np.stack([np.interp(grid, x, y) for x, y in curves])
    converged = [s["convergence"]["samples_to_convergence"] for s in summaries]
    done = [c for c in converged if c is not None]
    final = [s["final"]["success_rate"] for s in summaries]
    test = [json.loads((r / "test" / "metrics.json").read_text())["success_rate"] for r in runs]
    return {"label": label, "seeds": len(runs), "real_samples": grid.tolist(), "mean": values.mean(0).tolist(),
            "std": values.std(0).tolist(), "final_success": float(np.mean(final)),
            "final_success_std": float(np.std(final)), "kept_policy_test_success": float(np.mean(test)),
            "kept_policy_test_success_std": float(np.std(test)), "converged_runs": f"{len(done)}/{len(runs)}",
            "samples_to_convergence": float(np.mean(done)) if len(done) == len(runs) else None,
            "samples_to_convergence_each": converged,
            "wall_time_s": float(np.mean([s["wall_time_s"] for s in summaries]))}


def summarise(runs_dir: Path, rq1: bool, rq2: bool, sizes: tuple[int, ...]) -> dict:
    def runs_of(name: str) -> list[Path]:
        return sorted(p for p in runs_dir.glob(f"{name}-seed*") if (p / "test" / "metrics.json").exists())

    metrics: dict = {}
    if rq1:
        metrics["rq1"] = [_group(runs_of(f"mgh-{n}"), f"MGH {n / 1000:g}K") for n in sizes if runs_of(f"mgh-{n}")]
    if rq2:
        metrics["rq2_expert_samples"] = max(sizes)
        metrics["rq2"] = [_group(runs_of(f"{v}-{max(sizes)}"), v) for v in RQ2_VARIANTS
                          if runs_of(f"{v}-{max(sizes)}")]
        by = {g["label"]: g for g in metrics["rq2"]}
        mgh, her = by.get("mgh", {}).get("samples_to_convergence"), by.get("ddpg-her", {}).get("samples_to_convergence")
        metrics["mgh_vs_ddpg_her"] = {
            "mgh": mgh, "ddpg_her": her,
            "fewer_samples_pct": round(100 * (1 - mgh / her), 2) if mgh is not None and her else None,
            "paper": "MGH ≈2K, DDPG-HER ≈6.8K real samples: 70.59 % faster"}
    return metrics


PAPER_CONVERGENCE = {"mgh": "≈ 2,000", "ddpg-her": "≈ 6,800", "ddpg-gan": "not within 10K", "ddpg": "never",
                     "MGH 10K": "≈ 2,000", "MGH 8K": "≈ 4,000", "MGH 5K": "never", "MGH 2K": "never"}
"""Real samples to convergence in the paper (§5.3, Figures 3 and 4)."""

COLUMNS = [
    Column("final_success", "final success", kind="percent", digits=0, spread="final_success_std",
           tip="the last evaluation's success rate on the held-out seeds"),
    Column("kept_policy_test_success", "kept policy on test seeds", kind="percent", digits=0,
           spread="kept_policy_test_success_std", tip="each run's best evaluation, flown on separate test seeds"),
    Column("converged_runs", "seeds converged", kind="text",
           tip="converged: the first evaluation at ≥ 90 % after which none falls below 80 %"),
    Column("samples_to_convergence", "real samples to convergence", kind="count",
           missing="not every seed converged: a mean would hide the ones that did not (see per seed)"),
    Column("per_seed", "per seed", kind="text", tip="real samples to convergence of each seed; — never converged"),
    Column("paper", "paper", kind="text", tip="real samples to convergence in the paper (§5.3)"),
    Column("wall_time_s", "wall time per run", "min", kind="minutes", digits=1),
]


def _row(group: dict) -> dict:
    each = group["samples_to_convergence_each"]
    return {**group, "per_seed": " · ".join("—" if c is None else f"{c:,.0f}" for c in each),
            "paper": PAPER_CONVERGENCE.get(group["label"])}


def conclusion(metrics: dict) -> str:
    """What the study shows, from its figures: convergence of MGH against DDPG-HER, and whether the start
    (the pre-trained clone, before any real flight) leaves anything to learn."""
    said = []
    groups = metrics.get("rq2") or metrics.get("rq1") or []
    by = {g["label"]: g for g in metrics.get("rq2", [])}
    if "mgh" in by and "ddpg-her" in by:
        mgh, her = by["mgh"], by["ddpg-her"]
        if mgh["samples_to_convergence"] is not None and her["samples_to_convergence"] is not None:
            m, h = mgh["samples_to_convergence"], her["samples_to_convergence"]
            faster = f"{100 * (1 - m / h):.0f} % fewer" if h and m < h else "no fewer"
            said.append(f"MGH converges after {m:,.0f} real samples, DDPG-HER after {h:,.0f} ({faster}; the paper: "
                        "≈ 2K vs ≈ 6.8K, 70.59 % fewer)")
        else:
            said.append(f"MGH converged in {mgh['converged_runs']} seeds and DDPG-HER in {her['converged_runs']}, "
                        "so the paper's 70.59 % saving (≈ 2K vs ≈ 6.8K real samples) is not measured here")
    starts = [g["mean"][0] for g in groups if g["mean"]]
    if starts and min(starts) >= 0.9:
        lowest = "100 %" if min(starts) == 1 else f"{100 * min(starts):.0f} % or more"
        said.append(f"every run succeeds in {lowest} of held-out episodes before its first real flight (the "
                    "policy pre-trained on the expert data already flies the task), so the curves cannot "
                    "separate the methods")
    for g in metrics.get("rq1", []):
        if g["converged_runs"].startswith("0/"):
            said.append(f"{g['label']} converged in no seed (final {100 * g['final_success']:.0f} %)")
    if not said:
        said.append("see the curves")
    text = "; ".join(said)
    return text[0].upper() + text[1:] + "."


def _curve_chart(groups: list[dict], title: str) -> LineChart:
    chart = LineChart(title, "real samples flown", "success on held-out seeds", integer_x=True, y_percent=True,
                      y_range=(0.0, 1.0), references=[(0.9, "convergence threshold")],
                      sentence="Mean ± std over seeds; hover a point for its value, click a legend entry to hide "
                               "its run.")
    chart.series = [Series(g["label"], g["real_samples"], g["mean"], g["std"]) for g in groups]
    return chart


def write_report(metrics: dict, out: Path) -> Path:
    rq2_size = metrics.get("rq2_expert_samples", 10_000)
    page = Report("MGH study: RQ1 and RQ2", conclusion(metrics))
    page.text("Success rate of the deterministic policy on held-out QuadRoom seeds against the real samples flown "
              "during training (the expert dataset is in the buffer from the start and not counted). Kept policy: "
              "each run's best evaluation, flown on separate test seeds.")
    for key, title in (("rq1", "RQ1 (Figure 3): MGH by expert-data size"),
                       ("rq2", f"RQ2 (Figure 4): variants with {rq2_size:,} expert samples")):
        if metrics.get(key):
            columns = [Column("label", "run", kind="text"), Column("seeds", "seeds", kind="count"), *COLUMNS]
            page.heading(title).charts(_curve_chart(metrics[key], title))
            page.table(Table([_row(g) for g in metrics[key]], columns))
    return page.write(out)
