"""``mghdata eval coverage``: the test protocol and figures of the dissertation (``002_…`` §5.5, ch. 6) and Li
et al.'s code.

Every checkpoint of every run flies :mod:`mghdata.coverage.protocol`'s test — one fixed user
trace, 500 warm-up steps, 2,000 scored steps, deterministic actions — and every user's SINR is
kept at every scored step. A run is one seed of one algorithm (read from its ``config.yaml``);
runs of the same algorithm are aggregated as mean ± std over seeds. Baselines fly the same test
``baseline_runs`` times (shadowing seeds): ``gradient`` (the original's heuristic, the paper's
greedy), ``oracle`` (the best joint move at the users' true next positions: an upper reference
that sees the future), ``static`` (stay) and ``random``.

Figures: the SINR CDF of the final checkpoints (±1 std over seeds, medians marked: Figures
6.1/6.4/6.8/6.11/6.12), the mean SINR over the test of the checkpoints in order, training
curves (eq. 5.2 moving average), training time (Figure 6.13) and parameter counts (Table 6.1).
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import yaml

from eval.report import Column, LineChart, Report, Series, Table, spread_text
from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.log import BASELINE_PILOTS, baseline_pilot
from mghdata.coverage.protocol import TEST_STEPS, TEST_TRACE_SEED, WARMUP_STEPS, fly_test, test_env
from mghdata.errors import BadArgumentError, BadInputError
from mghdata.outputs import check_output, staged_output
from train.discrete import DiscretePolicy, RLConfig, checkpoints_of, coverage_settings
from train.progress import episode_progress

SINR_GRID = np.linspace(-30, 120, 601)
"""dB values where CDFs are sampled (so seeds can be averaged point by point); up to 120 dB, as a user in its
UAV's own cell has no path loss in the original's channel (about +107 dB)."""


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
    settings = coverage_settings(cfg)
    settings.pop("reward", None)  # what the learner was rewarded with does not change the test
    return {"algo": learner_label(cfg), "seed": cfg.get("seed"), "settings": settings, "summary": summary}


TUNED = {"update_every": "update every {}", "lr": "lr {:g}", "entropy_coef": "entropy {:g}", "q_target": "{} targets",
         "advantage_learning": "advantage learning {:g}", "lr_schedule": "{} learning rate", "dueling": "dueling",
         "average_policy": "policy averaged at {:g}"}
"""Learner settings a run's label names when they are not Table 5.1's."""


def learner_label(cfg: dict) -> str:
    """A run's row in the report: its algorithm, the network option when not Table 5.1's MLPs, and the settings of
    :data:`TUNED` it changed (``a2c groups, update every 5``)."""
    network = " groups" if cfg.get("encoder") == "groups" else " factored" if cfg.get("factored") else ""
    defaults = {f.name: f.default for f in fields(RLConfig)}
    changed = [text.format(cfg[key]) for key, text in TUNED.items() if key in cfg and cfg[key] != defaults[key]]
    return ", ".join([f"{cfg['algo']}{network}", *changed])


def _training_curve(run: Path) -> np.ndarray:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return np.array([r["moving_average"] for r in rows])


def evaluate(runs: list[Path], baselines: tuple[str, ...] = BASELINE_PILOTS, baseline_runs: int = 10,
             settings: dict | None = None, warmup: int = WARMUP_STEPS, steps: int = TEST_STEPS,
             progress: bool = True) -> dict:
    """Fly the test with every checkpoint of ``runs`` and the baselines (a progress bar over the flights); returns
    the metrics. ``settings`` (``CoverageEnv`` keywords, e.g. ``{"preset": "li2019"}``) are the runs' own when there
    are runs."""
    unknown = sorted(set(baselines) - set(BASELINE_PILOTS))
    if unknown:
        raise BadArgumentError(f"unknown baselines {', '.join(unknown)}; choose from {', '.join(BASELINE_PILOTS)}")
    metas = {run: _run_meta(run) for run in runs}
    kinds = {json.dumps(m["settings"], sort_keys=True) for m in metas.values()}
    if len(kinds) > 1:
        raise BadInputError("runs were trained on different coverage settings; evaluate them separately",
                            ", ".join(str(r) for r in runs))
    if metas:
        settings = next(iter(metas.values()))["settings"]
    env = test_env(settings or {}, warmup, steps)
    outage_db = env.cfg.outage_sinr_db
    groups: dict[str, dict] = {}
    checkpoints = {run: checkpoints_of(run) for run in metas}
    flights = sum(len(c) for c in checkpoints.values()) + sum(1 if b == "static" else baseline_runs for b in baselines)
    with episode_progress(flights, "test flights", progress) as advance:
        for run, meta in metas.items():
            per_checkpoint = []
            for i, checkpoint in enumerate(checkpoints[run]):
                policy = DiscretePolicy.load(checkpoint, deterministic=True, seed=i)
                per_checkpoint.append(fly_test(env, lambda obs, _env, p=policy: p(obs), int(meta["seed"] or 0),
                                               warmup))
                advance()
            group = groups.setdefault(meta["algo"], {"runs": []})
            group["runs"].append({"run": str(run), "seed": meta["seed"], "final": per_checkpoint[-1],
                                  "over_checkpoints": np.concatenate(per_checkpoint), "curve": _training_curve(run),
                                  "wall_time_s": meta["summary"]["wall_time_s"],
                                  "model_parameters": meta["summary"].get("model_parameters"),
                                  "training_parameters": meta["summary"].get("training_parameters")})
        for name in baselines:
            groups[name] = {"runs": []}
            for seed in range(1 if name == "static" else baseline_runs):  # static is deterministic but for shadowing
                groups[name]["runs"].append({"seed": seed, "final": fly_test(env, baseline_pilot(name, seed), seed,
                                                                             warmup)})
                advance()
    metrics = _aggregate(groups, outage_db, env)
    metrics.update(warmup_steps=warmup, test_steps=steps)
    return metrics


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
    gradient = next((r for r in table if r["algorithm"] == "gradient"), None)
    for row in table:
        if gradient is not None:
            row["median_gain_over_gradient_db"] = row["median_sinr_db"] - gradient["median_sinr_db"]
    return {"table": table, "series": series, "sinr_grid_db": SINR_GRID.tolist(), "outage_sinr_db": outage_db,
            "test_trace_seed": TEST_TRACE_SEED, "environment": asdict(env.cfg)}


PAPER_MEDIAN_DB = {"gradient": -3.00, "a3c": 2.15, "a2c": 4.40, "adqn": 6.63}
"""Median test SINR in the dissertation (ch. 6); its "greedy" is the original's gradient heuristic."""

COLUMNS = [
    Column("algorithm", "algorithm", kind="text"),
    Column("seeds", "seeds", kind="count", tip="runs (learners) or repetitions (baselines) aggregated"),
    Column("median_sinr_db", "median SINR", "dB", spread="median_sinr_db_std", tip="median over every user and step"),
    Column("paper_median_db", "dissertation's median", "dB", missing="the dissertation has no such algorithm"),
    Column("mean_sinr_db", "mean SINR", "dB", spread="mean_sinr_db_std"),
    Column("outage_share", "users in outage", kind="percent", digits=1, spread="outage_share_std"),
    Column("median_gain_over_gradient_db", "median vs gradient", "dB",
           missing="no gradient baseline in this evaluation"),
    Column("train_time_s", "training time", "min", kind="minutes", digits=1, spread="train_time_s_std",
           missing="a baseline: nothing to train"),
    Column("model_parameters", "parameters", kind="count", missing="a baseline: no model"),
]


def conclusion(metrics: dict) -> str:
    """The best learner against the paper's greedy (the gradient heuristic), static, random and the oracle."""
    rows = {r["algorithm"]: r for r in metrics["table"]}
    learners = [r for r in metrics["table"] if "train_time_s" in r]
    said = []
    if learners:
        best = max(learners, key=lambda r: r["median_sinr_db"])
        algo, _, option = best["algorithm"].partition(" ")  # "a2c groups, lr 0.001" -> A2C (groups, lr 0.001)
        said.append(f"Best learner: {algo.upper()}{f' ({option})' if option else ''} at "
                    f"{spread_text(best['median_sinr_db'], best['median_sinr_db_std'], best['seeds'])} dB median SINR")
        for name in ("gradient", "static", "random"):
            if name in rows:
                gap = best["median_sinr_db"] - rows[name]["median_sinr_db"]
                said.append(f"{abs(gap):.2f} dB {'above' if gap >= 0 else 'below'} {name} "
                            f"({rows[name]['median_sinr_db']:.2f} dB)")
        if "static" in rows and "oracle" in rows:
            span = rows["oracle"]["median_sinr_db"] - rows["static"]["median_sinr_db"]
            closed = (best["median_sinr_db"] - rows["static"]["median_sinr_db"]) / span if span > 0 else 0.0
            oracle = f"the oracle ({rows['oracle']['median_sinr_db']:.2f} dB, which sees the users' next positions)"
            said.append(f"closing {100 * closed:.0f} % of the gap from static to {oracle}" if closed > 0 else
                        f"none of the gap from static to {oracle} is closed")
    elif "gradient" in rows:
        g = rows["gradient"]
        said.append(f"The gradient baseline (the paper's greedy) reaches {g['median_sinr_db']:.2f} dB median SINR "
                    f"with {100 * g['outage_share']:.0f} % of users in outage (the dissertation: −3.00 dB, 80 %)")
    if not said:
        return "No algorithm was evaluated."
    text = "; ".join(said)
    return text[0].upper() + text[1:] + "."


def _charts(metrics: dict) -> list[LineChart]:
    grid = metrics["sinr_grid_db"]
    cdf = LineChart("SINR of all users over the test episode", "user SINR (dB)", "share of users at or below",
                    y_percent=True, y_range=(0.0, 1.0), references=[(0.5, "median")],
                    sentence="CDF of the final checkpoints, ±1 std over seeds; further right is better.")
    for row in metrics["table"]:
        s = metrics["series"][row["algorithm"]]
        cdf.series.append(Series(f"{row['algorithm']} (median {row['median_sinr_db']:.2f} dB)", grid, s["cdf_mean"],
                                 s["cdf_std"], dashed="train_time_s" not in row))
    charts = [cdf]
    learned = [r["algorithm"] for r in metrics["table"] if "test_mean_sinr" in metrics["series"][r["algorithm"]]]
    if learned:
        test = LineChart("Mean user SINR during testing", "test step (checkpoints in training order)",
                         "mean SINR (dB)", integer_x=True, sentence="Every checkpoint flew the same test trace.")
        train = LineChart("Training", "training episode", "moving-average return (eq. 5.2)", integer_x=True,
                          sentence="±1 std over seeds.")
        for name in learned:
            s = metrics["series"][name]
            test.series.append(Series(name, list(range(len(s["test_mean_sinr"]))), s["test_mean_sinr"],
                                      s["test_mean_sinr_std"]))
            train.series.append(Series(name, list(range(1, len(s["training_mean"]) + 1)), s["training_mean"],
                                       s["training_std"]))
        charts += [test, train]
    return charts


def write_report(metrics: dict, out: Path) -> Path:
    rows = [{**r, "paper_median_db": PAPER_MEDIAN_DB.get(r["algorithm"])} for r in metrics["table"]]
    page = Report("UAV coverage: test SINR", conclusion(metrics))
    page.text(f"Every checkpoint of every run flew the same test user trace (seed {metrics['test_trace_seed']}): "
              f"{metrics['warmup_steps']:,} warm-up steps, then {metrics['test_steps']:,} scored steps, acting "
              f"deterministically; the table and the CDF use each run's final checkpoint. Outage: SINR ≤ "
              f"{metrics['outage_sinr_db']:g} dB. Baselines: <i>gradient</i> (the original code's heuristic, the "
              "paper's greedy: each UAV moves toward the half-plane whose users have the lowest SINR), <i>oracle</i> "
              "(the best of all joint moves at the users' true next positions: an upper reference, it sees the "
              "future), <i>static</i> (UAVs stay), <i>random</i>.")
    page.heading("Figures").table(Table(rows, COLUMNS, sentence="Learners are mean ± std over runs; baselines over "
                                                                "repetitions."))
    page.heading("Charts").charts(*_charts(metrics))
    return page.write(out)


def eval_coverage(runs: list[Path], output: Path, baselines: tuple[str, ...] = BASELINE_PILOTS,
                  baseline_runs: int = 10, settings: dict | None = None, warmup: int = WARMUP_STEPS,
                  steps: int = TEST_STEPS, overwrite: bool = False) -> dict:
    """Evaluate, then write ``report.html`` and ``metrics.json`` into ``output``."""
    check_output(output, overwrite, inputs=runs)  # before the evaluation, not after it
    metrics = evaluate([Path(r) for r in runs], baselines, baseline_runs, settings, warmup, steps)
    with staged_output(output, overwrite, inputs=runs) as out:
        out.mkdir(parents=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str))
        write_report(metrics, out)
    return metrics
