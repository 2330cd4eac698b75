"""``mghdata eval coverage``: the dissertation's test protocol and figures (``002_…`` §5.5, ch. 6).

Every checkpoint of every run flies the test environment — one fixed user
movement trace, 200 steps — and every user's SINR is kept at every step. A
run is one seed of one algorithm (read from its ``config.yaml``); runs of the
same algorithm are aggregated as mean ± std over seeds. ADQN acts greedily on
its Q values; the actor-critics sample their policy (seeded).

Figures: the SINR CDF of the final checkpoints (±1 std over seeds, medians
marked: Figures 6.1/6.4/6.8/6.11/6.12), the mean SINR over the test episodes of
the checkpoints in order (the dissertation's "2000 timesteps"), training
curves (eq. 5.2 moving average), training time (Figure 6.13) and parameter
counts (Table 6.1). Baselines: ``greedy`` (§5.4: the best joint move for the
next step; ``greedy_runs`` times, as §6.1 ran it 10 times), ``greedy-formation``
(one direction for all UAVs, the literal reading of §5.4) and ``static`` (UAVs
stay at their start cells).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from eval.report import html_page, html_table, pyplot
from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.log import CoveragePilot, baseline_pilot
from mghdata.errors import BadInputError
from mghdata.outputs import check_output, staged_output
from train.discrete import TEST_TRACE_SEED, DiscretePolicy, checkpoints_of

SINR_GRID = np.linspace(-30, 70, 401)
"""dB values where CDFs are sampled (so seeds can be averaged point by point)."""


def fly_test(env: CoverageEnv, act: CoveragePilot, seed: int) -> np.ndarray:
    """One test episode; returns every user's SINR at every step, shape (steps, users)."""
    obs, _ = env.reset(seed=seed)
    sinr, truncated = [], False
    while not truncated:
        obs, _, _, truncated, info = env.step(act(obs, env))
        sinr.append(info["sinr_db"])
    return np.array(sinr)


def _summary(sinr: np.ndarray, outage_db: float) -> dict:
    return {"median_sinr_db": float(np.median(sinr)), "mean_sinr_db": float(sinr.mean()),
            "outage_share": float((sinr <= outage_db).mean())}


def _cdf(sinr: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.sort(sinr.ravel()), SINR_GRID, side="right") / sinr.size


def _run_meta(run: Path) -> dict:
    try:
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        summary = json.loads((run / "summary.json").read_text())
    except FileNotFoundError as exc:
        raise BadInputError(f"is not a finished training run (no {Path(exc.filename).name})", run) from None
    except (yaml.YAMLError, json.JSONDecodeError):
        raise BadInputError("has a damaged config.yaml or summary.json", run) from None
    if not isinstance(cfg, dict) or cfg.get("env") != "coverage":
        raise BadInputError("is not a coverage run (its config.yaml has env != coverage)", run)
    return {"algo": cfg["algo"], "seed": cfg.get("seed"), "uavs": cfg.get("uavs", 4),
            "env_options": cfg.get("env_options") or {}, "summary": summary}


def _training_curve(run: Path) -> np.ndarray:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return np.array([r["moving_average"] for r in rows])


def evaluate(runs: list[Path], greedy: bool = True, greedy_runs: int = 10, static: bool = True,
             uavs: int = 4, env_options: dict | None = None) -> dict:
    """Fly the test trace with every checkpoint of ``runs`` and the baselines; returns the metrics."""
    metas = {run: _run_meta(run) for run in runs}
    settings = {(m["uavs"], json.dumps(m["env_options"], sort_keys=True)) for m in metas.values()}
    if len(settings) > 1:
        raise BadInputError("runs were trained on different coverage settings; evaluate them separately",
                            ", ".join(str(r) for r in runs))
    if metas:
        first = next(iter(metas.values()))
        uavs, env_options = first["uavs"], first["env_options"]
    env = CoverageEnv(n_uavs=uavs, fixed_trace_seed=TEST_TRACE_SEED, **(env_options or {}))
    outage_db = env.cfg.outage_sinr_db
    groups: dict[str, dict] = {}
    for run, meta in metas.items():
        checkpoints = checkpoints_of(run)
        per_checkpoint = []
        for i, checkpoint in enumerate(checkpoints):
            policy = DiscretePolicy.load(checkpoint, seed=i)
            per_checkpoint.append(fly_test(env, lambda obs, _env, p=policy: p(obs), seed=int(meta["seed"] or 0)))
        group = groups.setdefault(meta["algo"], {"runs": []})
        group["runs"].append({"run": str(run), "seed": meta["seed"], "final": per_checkpoint[-1],
                              "over_checkpoints": np.concatenate(per_checkpoint), "curve": _training_curve(run),
                              "wall_time_s": meta["summary"]["wall_time_s"],
                              "model_parameters": meta["summary"].get("model_parameters"),
                              "training_parameters": meta["summary"].get("training_parameters")})
    baselines = (["greedy", "greedy-formation"] if greedy else []) + (["static"] if static else [])
    for name in baselines:
        seeds = range(1 if name == "static" else greedy_runs)  # static is deterministic but for shadowing
        groups[name] = {"runs": [{"seed": s, "final": fly_test(env, baseline_pilot(name), seed=s)} for s in seeds]}
    return _aggregate(groups, outage_db, env)


def _aggregate(groups: dict[str, dict], outage_db: float, env: CoverageEnv) -> dict:
    table, series = [], {}
    for name, group in groups.items():
        runs = group["runs"]
        per_seed = [_summary(r["final"], outage_db) for r in runs]
        row = {"algorithm": name, "seeds": len(runs)}
        for key in ("median_sinr_db", "mean_sinr_db", "outage_share"):
            values = np.array([s[key] for s in per_seed])
            row[key], row[f"{key}_std"] = float(values.mean()), float(values.std())
        if "wall_time_s" in runs[0]:
            times = np.array([r["wall_time_s"] for r in runs])
            row.update(train_time_s=float(times.mean()), train_time_s_std=float(times.std()),
                       model_parameters=runs[0]["model_parameters"],
                       training_parameters=runs[0]["training_parameters"])
        table.append(row)
        cdfs = np.stack([_cdf(r["final"]) for r in runs])
        series[name] = {"cdf_mean": cdfs.mean(0).tolist(), "cdf_std": cdfs.std(0).tolist(),
                        "per_seed": [{"seed": r.get("seed"), "run": r.get("run"), **s} for r, s in zip(runs, per_seed)]}
        if "over_checkpoints" in runs[0]:
            over = np.stack([r["over_checkpoints"].mean(-1) for r in runs])
            series[name].update(test_mean_sinr=over.mean(0).tolist(), test_mean_sinr_std=over.std(0).tolist())
            length = min(len(r["curve"]) for r in runs)
            curves = np.stack([r["curve"][:length] for r in runs])
            series[name].update(training_mean=curves.mean(0).tolist(), training_std=curves.std(0).tolist())
    greedy = next((r for r in table if r["algorithm"] == "greedy"), None)
    for row in table:
        if greedy is not None:
            row["median_gain_over_greedy_db"] = row["median_sinr_db"] - greedy["median_sinr_db"]
    return {"table": table, "series": series, "sinr_grid_db": SINR_GRID.tolist(), "outage_sinr_db": outage_db,
            "test_trace_seed": TEST_TRACE_SEED, "environment": asdict(env.cfg)}


def _save(plt: object, fig: object, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _plots(metrics: dict, out: Path) -> list[str]:
    plt = pyplot()
    grid = np.array(metrics["sinr_grid_db"])
    files = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for row in metrics["table"]:
        s = metrics["series"][row["algorithm"]]
        mean, std = np.array(s["cdf_mean"]), np.array(s["cdf_std"])
        line, = ax.plot(grid, mean, label=f"{row['algorithm']} (median {row['median_sinr_db']:.2f} dB)")
        ax.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.15)
        ax.axvline(row["median_sinr_db"], color=line.get_color(), ls=":", lw=1)
    ax.axhline(0.5, color="grey", lw=0.5)
    ax.set(xlabel="user SINR (dB)", ylabel="CDF", title="SINR of all users over the test episode (±1 std over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    files.append(_save(plt, fig, out, "sinr_cdf.png"))
    learned = [r["algorithm"] for r in metrics["table"] if "test_mean_sinr" in metrics["series"][r["algorithm"]]]
    if learned:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        for name in learned:
            s = metrics["series"][name]
            for ax, key, std_key in ((axes[0], "test_mean_sinr", "test_mean_sinr_std"),
                                     (axes[1], "training_mean", "training_std")):
                mean, std = np.array(s[key]), np.array(s[std_key])
                line, = ax.plot(mean, label=name, lw=1)
                ax.fill_between(np.arange(len(mean)), mean - std, mean + std, color=line.get_color(), alpha=0.15)
        axes[0].set(xlabel="test step (checkpoints in training order, one episode each)", ylabel="mean SINR (dB)",
                    title="Mean user SINR during testing")
        axes[1].set(xlabel="training episode", ylabel="moving-average return (eq. 5.2)", title="Training")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        files.append(_save(plt, fig, out, "sinr_over_time.png"))
        fig, ax = plt.subplots(figsize=(5, 3.5))
        rows = [r for r in metrics["table"] if r["algorithm"] in learned]
        ax.bar([r["algorithm"] for r in rows], [r["train_time_s"] / 60 for r in rows],
               yerr=[r["train_time_s_std"] / 60 for r in rows], capsize=4)
        ax.set(ylabel="minutes", title="Training time")
        files.append(_save(plt, fig, out, "training_time.png"))
    return files


def write_report(metrics: dict, out: Path) -> Path:
    images = _plots(metrics, out)
    keys = ["algorithm", "seeds", "median_sinr_db", "median_sinr_db_std", "mean_sinr_db", "outage_share",
            "median_gain_over_greedy_db", "train_time_s", "model_parameters", "training_parameters"]
    intro = ("<p>Every checkpoint of every run flew the same test user trace (seed "
             f"{metrics['test_trace_seed']}); the table and the CDF use each run's final checkpoint. Outage: "
             f"SINR ≤ {metrics['outage_sinr_db']:g} dB. The dissertation reports medians of −3.00 (greedy), "
             "2.15 (A3C), 4.40 (A2C) and 6.63 dB (ADQN), and outages of 80 % (greedy) vs 18 % (ADQN).</p>")
    page = html_page("UAV coverage: test SINR", intro + html_table(metrics["table"], keys), images, metrics)
    (out / "report.html").write_text(page)
    return out / "report.html"


def eval_coverage(runs: list[Path], output: Path, greedy: bool = True, greedy_runs: int = 10,
                  overwrite: bool = False) -> dict:
    """Evaluate, then write ``report.html``, ``metrics.json`` and the PNGs into ``output``."""
    check_output(output, overwrite, inputs=runs)  # before the evaluation, not after it
    metrics = evaluate([Path(r) for r in runs], greedy=greedy, greedy_runs=greedy_runs)
    with staged_output(output, overwrite, inputs=runs) as out:
        out.mkdir(parents=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str))
        write_report(metrics, out)
    return metrics
