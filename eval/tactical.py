"""``mghdata eval tactical``: BC and PPO runs against the rule-based F-16s, as the paper's Figures 5–8.

Every run (a ``train bc`` or ``train ppo`` folder) flies ``episodes`` engagements of its
scenario on held-out seeds, beside the rule-based F-16s (the behaviour it imitates and must
beat) and a random pilot on the same seeds. Figures: the runs' training curves — enemy hit and
own hit per episode against agent-steps, smoothed over ``smoothing`` episodes (the paper's
Figures 5–8), a BC run as a flat line at its evaluated level — and the evaluated enemy hit /
own hit / outcomes. Tables: the evaluation, and enemy hit at equal agent-steps per run
("BC-only vs RL-only vs BC+RL").
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from eval.report import Column, LineChart, Report, Series, Table
from mghdata.errors import BadInputError
from mghdata.outputs import check_output, staged_output
from mghdata.tactical.vec_env import TacticalVecEnv, first_episodes
from train.tactical_policy import TacticalPolicyPilot, load_policy

HELD_OUT_SEED = 10**9
"""Evaluation seeds start here; training draws its own from the run's seed."""
BASELINES = ("rules", "random")


def fly(scenario: str, pilot: str | TacticalPolicyPilot, episodes: int, seed: int = HELD_OUT_SEED,
        random_start: bool = False, max_steps: int | None = None) -> dict:
    """``episodes`` first episodes of ``scenario`` flown by ``pilot`` (a policy, ``rules`` or ``random``)."""
    env = TacticalVecEnv(scenario, episodes, layout="groups", random_start=random_start, max_steps=max_steps)
    policy = pilot if isinstance(pilot, str) else (lambda obs, mask: pilot(obs, mask))
    out = first_episodes(env, policy, seed=seed)
    outcomes = list(out["outcome"])
    timeouts = out["enemies_alive"][out["outcome"] == "timeout"]
    names = [env.sim.names[i] for i in env.enemy_idx]
    return {"alive_at_timeout": {name: int(n) for name, n in zip(names, timeouts.sum(0))},
            "episodes": episodes, "enemy_hit": float(out["enemy_hit"].mean()),
            "enemy_hit_std": float(out["enemy_hit"].std()), "own_hit": float(out["own_hit"].mean()),
            "own_hit_std": float(out["own_hit"].std()), "length": float(out["length"].mean()),
            **{f"{k}_rate": outcomes.count(k) / len(outcomes) for k in ("win", "draw", "loss", "timeout")}}


def run_info(run: Path) -> dict:
    """What a BC/PPO run folder is: stage, algo, scenario, start, training curve."""
    _, meta = load_policy(run)
    spec = meta["spec"]
    config = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").exists() else {}
    scenario = config.get("scenario") or spec.get("extra", {}).get("scenario")
    if not scenario:
        raise BadInputError("does not say which scenario it flies (no scenario in config.yaml)", run)
    info = {"run": run.name, "path": str(run), "stage": meta.get("stage", "?"), "algo": meta.get("algo", "?"),
            "scenario": scenario, "init": Path(config["init"]).name if config.get("init") else None,
            "steps": int(meta.get("steps", 0))}
    return info


def training_curve(run: Path, smoothing: int) -> dict[str, list[float]]:
    """Enemy hit / own hit from ``metrics.jsonl``, moving-averaged over ``smoothing`` episodes, at each update."""
    path = run / "metrics.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
    rows = [r for r in rows if "enemy_hit" in r]
    if not rows:
        return {}
    steps = np.array([r["steps"] for r in rows], float)
    last = np.r_[np.flatnonzero(np.diff(steps)), len(steps) - 1]    # one point per update: its last episode
    out = {"steps": steps[last].tolist()}
    for key in ("enemy_hit", "own_hit"):
        x = np.array([r[key] for r in rows], float)
        c = np.cumsum(np.insert(x, 0, 0.0))
        k = np.minimum(np.arange(1, len(x) + 1), smoothing)
        out[key] = ((c[1:] - c[np.arange(1, len(x) + 1) - k]) / k)[last].tolist()
    return out


def at_steps(curve: dict, marks: list[int]) -> dict[str, float | None]:
    """The smoothed enemy hit at each agent-step mark (the last value reached by then)."""
    if not curve:
        return {}
    steps, hit = np.array(curve["steps"]), np.array(curve["enemy_hit"])
    out = {}
    for m in marks:
        i = np.searchsorted(steps, m, side="right") - 1
        out[f"enemy_hit@{m // 1000}K"] = float(hit[i]) if i >= 0 and steps[-1] >= m else None
    return out


def evaluate(runs: list[Path], episodes: int = 100, seed: int = HELD_OUT_SEED, smoothing: int = 20,
             deterministic: bool = False) -> dict:
    infos = [run_info(Path(r)) for r in runs]
    scenarios = sorted({i["scenario"] for i in infos})
    baselines = {s: {b: fly(s, b, episodes, seed) for b in BASELINES} for s in scenarios}
    max_steps = max([i["steps"] for i in infos] + [1])
    marks = [m for m in (25_000, 50_000, 100_000, 140_000, 200_000, 400_000, 700_000) if m <= max_steps] or [max_steps]
    table, curves = [], {}
    for info in infos:
        env = TacticalVecEnv(info["scenario"], 1, layout="groups")
        pilot = TacticalPolicyPilot.load(info["path"], env.layout, deterministic=deterministic, seed=seed)
        result = fly(info["scenario"], pilot, episodes, seed)
        rules = baselines[info["scenario"]]["rules"]
        curve = training_curve(Path(info["path"]), smoothing)
        curves[info["run"]] = curve
        table.append({**info, **result, "enemy_hit_vs_rules": result["enemy_hit"] - rules["enemy_hit"],
                      **at_steps(curve, marks)})
    return {"episodes": episodes, "seed": seed, "deterministic": deterministic, "smoothing": smoothing,
            "marks": marks, "baselines": baselines, "runs": table, "curves": curves}


PAPER = {("a2g-3v2", "bc"): "400 / 600", ("a2g-3v2", "rl"): "513 / 600 at 140K",
         ("a2g-3v2", "bc+rl"): "590 / 600 at 400K", ("a2a-3v3", "rl"): "913 / 1000 at 700K",
         ("a2a-3v3", "bc+rl"): "913 / 1000 at 700K"}
"""The paper's enemy hit (§5.3, Figures 5–8) by scenario and recipe."""

OUTCOMES = [Column(f"{k}_rate", k, kind="percent", digits=0) for k in ("win", "draw", "loss", "timeout")]
EVALUATED = [
    Column("enemy_hit", "enemy hit", spread="enemy_hit_std", digits=0,
           tip="+200 per enemy destroyed, linear in damage"),
    Column("own_hit", "own hit", spread="own_hit_std", digits=0, tip="−500 per own aircraft destroyed"),
    *OUTCOMES,
    Column("length", "length", "steps", digits=0),
]


def recipe(info: dict) -> str:
    """``bc``, ``rl`` (PPO from scratch) or ``bc+rl`` (PPO from a BC run): the paper's three curves."""
    return "bc" if info["stage"] == "bc" else "bc+rl" if info.get("init") else "rl"


def conclusion(metrics: dict) -> str:
    """Per scenario: the best run against the rule-based F-16s it imitates, its timeouts, and the paper."""
    said = []
    for scenario in sorted({r["scenario"] for r in metrics["runs"]}):
        runs = [r for r in metrics["runs"] if r["scenario"] == scenario]
        best = max(runs, key=lambda r: r["enemy_hit"])
        rules = metrics["baselines"][scenario]["rules"]["enemy_hit"]
        gap = best["enemy_hit"] - rules
        text = (f"on {scenario} the best run, {best['run']} ({recipe(best)}), hits {best['enemy_hit']:.0f} ± "
                f"{best['enemy_hit_std']:.0f} per engagement, {abs(gap):.0f} {'above' if gap >= 0 else 'below'} the "
                f"rule-based F-16s ({rules:.0f}), with {100 * best['timeout_rate']:.0f} % timeouts")
        paper = PAPER.get((scenario, recipe(best)))
        said.append(text + (f"; the paper's {recipe(best).upper()}: {paper}" if paper else ""))
    text = "; ".join(said) or "no run evaluated"
    return text[0].upper() + text[1:] + "."


def _charts(metrics: dict) -> list[LineChart]:
    charts = []
    for scenario in sorted({r["scenario"] for r in metrics["runs"]}):
        for key, label in (("enemy_hit", "enemy hit"), ("own_hit", "own hit")):
            base = metrics["baselines"][scenario]
            chart = LineChart(f"{scenario}: {label} per episode", "agent-steps", f"{label} (smoothed)",
                              integer_x=True, references=[(base[n][key], f"{n} F-16s") for n in BASELINES],
                              sentence=f"Training curves, moving average over {metrics['smoothing']} episodes.")
            for r in (r for r in metrics["runs"] if r["scenario"] == scenario):
                curve = metrics["curves"].get(r["run"])
                if curve:
                    chart.series.append(Series(f"{r['run']} ({recipe(r)})", curve["steps"], curve[key]))
                else:  # a BC run has no curve: its evaluated level
                    chart.references.append((r[key], f"{r['run']} ({recipe(r)}, evaluated)"))
            if chart.series:  # a scenario of BC runs alone: their levels are in the tables
                charts.append(chart)
    return charts


def write_report(metrics: dict, out: Path) -> Path:
    how = "deterministically" if metrics["deterministic"] else "sampling its actions"
    page = Report("Tactical CGF: BC and PPO vs the rule-based F-16s", conclusion(metrics))
    page.text(f"Each run flew {metrics['episodes']:,} engagements of its scenario from constant starts on held-out "
              f"seeds (from {metrics['seed']:,}), {how}; the rule-based and random F-16s flew the same seeds. Enemy "
              "hit: +200 per enemy destroyed, linear in damage; own hit: −500 per own destruction (paper §5.3; at "
              "most 600 with three enemies on 3-2 air-to-ground, 1000 with five on 3-3 air-to-air).")
    runs = [{**r, "recipe": recipe(r), "paper": PAPER.get((r["scenario"], recipe(r)))}
            for r in metrics["runs"]]
    page.heading("Evaluation").table(Table(runs, [
        Column("run", "run", kind="text"),
        Column("recipe", "recipe", kind="text", tip="bc: behaviour cloning; rl: PPO from scratch; bc+rl: PPO from BC"),
        Column("scenario", "scenario", kind="text"), Column("steps", "agent-steps", kind="count"), *EVALUATED,
        Column("enemy_hit_vs_rules", "vs rules", digits=0, tip="enemy hit minus the rule-based F-16s'"),
        Column("paper", "paper's enemy hit", kind="text", missing="the paper has no such curve")],
        sentence="± is the spread over engagements.", seeds_key="episodes"))
    _timeout_tables(page, metrics)
    base_rows = [{"scenario": s, "pilot": f"{name} F-16s", **v} for s, b in metrics["baselines"].items()
                 for name, v in b.items()]
    page.heading("Baselines").table(Table(base_rows, [Column("scenario", "scenario", kind="text"),
                                                      Column("pilot", "pilot", kind="text"), *EVALUATED],
                                          seeds_key="episodes"))
    if any(metrics["curves"].values()):  # BC runs alone have no training curve
        page.heading("Training").charts(*_charts(metrics))
        marks = [Column(f"enemy_hit@{m // 1000}K", f"at {m:,}", digits=0, missing="the run stopped before")
                 for m in metrics["marks"]]
        page.table(Table(runs, [Column("run", "run", kind="text"), Column("recipe", "recipe", kind="text"), *marks],
                         sentence="Smoothed enemy hit at equal agent-steps (the paper's BC-only vs RL-only vs "
                                  "BC+RL)."))
    return page.write(out)


def _timeout_tables(page: Report, metrics: dict) -> None:
    """Per scenario: how many engagements of each run and of the rules timed out, and which enemies they left
    alive (the targets the agents could not finish: issue 31's first question)."""
    for scenario in sorted({r["scenario"] for r in metrics["runs"]}):
        rules = metrics["baselines"][scenario]["rules"]
        pilots = [*(r for r in metrics["runs"] if r["scenario"] == scenario), {**rules, "run": "rules F-16s"}]
        names = list(rules["alive_at_timeout"])
        rows = [{"run": p["run"], "timeouts": round(p["timeout_rate"] * p["episodes"]),
                 **{f"alive {n}": p["alive_at_timeout"].get(n) for n in names}} for p in pilots]
        page.heading(f"Timeouts on {scenario}").table(Table(rows, [
            Column("run", "run", kind="text"), Column("timeouts", "timeouts", kind="count"),
            *(Column(f"alive {n}", f"{n} alive", kind="count") for n in names)],
            sentence="Engagements that ran out of time, and in how many of them each enemy was still alive."))


def eval_tactical(runs: list[Path], output: Path, episodes: int = 100, seed: int = HELD_OUT_SEED,
                  smoothing: int = 20, deterministic: bool = False, overwrite: bool = False) -> dict:
    """Evaluate, then write ``report.html`` and ``metrics.json`` into ``output``."""
    check_output(output, overwrite, inputs=runs)  # before the evaluation, not after it
    metrics = evaluate(runs, episodes, seed, smoothing, deterministic)
    with staged_output(output, overwrite, inputs=runs) as out:
        out.mkdir(parents=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        write_report(metrics, out)
    return metrics
