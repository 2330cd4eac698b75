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

from eval.report import html_page, html_table, pyplot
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
    return {"episodes": episodes, "enemy_hit": float(out["enemy_hit"].mean()),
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


def _plots(metrics: dict, out: Path) -> list[str]:
    plt = pyplot()
    files = []
    for scenario in sorted({r["scenario"] for r in metrics["runs"]}):
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
        for ax, key, label in ((axes[0], "enemy_hit", "enemy hit"), (axes[1], "own_hit", "own hit")):
            for r in (r for r in metrics["runs"] if r["scenario"] == scenario):
                curve = metrics["curves"].get(r["run"])
                if curve:
                    ax.plot(np.array(curve["steps"]) / 1000, curve[key], lw=1.2, label=f"{r['run']} ({r['stage']})")
                else:
                    ax.axhline(r[key], ls="--", lw=1.2, label=f"{r['run']} ({r['stage']}, evaluated)")
            for name, style in (("rules", ":"), ("random", "-.")):
                ax.axhline(metrics["baselines"][scenario][name][key], color="grey", ls=style, lw=1,
                           label=f"{name} F-16s")
            ax.set(xlabel="agent-steps (thousands)", ylabel=f"{label} per episode (smoothed)",
                   title=f"{scenario}: {label}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"curves_{scenario}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(metrics["runs"]) + 3), 3.8))
    labels, values, errs = [], [], []
    for scenario, base in metrics["baselines"].items():
        for name in BASELINES:
            labels.append(f"{name}\n{scenario}")
            values.append(base[name]["enemy_hit"])
            errs.append(base[name]["enemy_hit_std"])
    for r in metrics["runs"]:
        labels.append(f"{r['run']}\n{r['scenario']}")
        values.append(r["enemy_hit"])
        errs.append(r["enemy_hit_std"])
    n_base = len(values) - len(metrics["runs"])
    colours = ["grey"] * n_base + ["tab:blue"] * len(metrics["runs"])
    ax.bar(range(len(values)), values, yerr=errs, capsize=3, color=colours)
    ax.set_xticks(range(len(values)), labels, fontsize=7)
    ax.set(ylabel="enemy hit per episode (± std)",
           title=f"Evaluation: {metrics['episodes']} held-out engagements each (grey: baselines)")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out / "evaluation.png", dpi=110)
    plt.close(fig)
    return [*files, "evaluation.png"]


def write_report(metrics: dict, out: Path) -> Path:
    images = _plots(metrics, out)
    base_rows = [{"scenario": s, "pilot": name, **v} for s, b in metrics["baselines"].items() for name, v in b.items()]
    keys = ["episodes", "enemy_hit", "enemy_hit_std", "own_hit", "own_hit_std", "win_rate", "draw_rate", "loss_rate",
            "timeout_rate", "length"]
    marks = [f"enemy_hit@{m // 1000}K" for m in metrics["marks"]]
    how = "deterministically" if metrics["deterministic"] else "sampling its actions"
    intro = (f"<p>Each run flew {metrics['episodes']} engagements of its scenario from constant starts on held-out "
             f"seeds (from {metrics['seed']}), {how}"
             "; the rule-based and random F-16s flew the same seeds. Enemy hit: +200 per enemy destroyed, linear in "
             "damage; own hit: −500 per own destruction (paper §5.3; max 600 with one agent and three enemies, 1000 "
             "with two). The paper: RL-only 513/600 on 3-2 air-to-ground after 140K steps; BC 400, BC+RL 590/600 "
             "after 400K; 3-3 air-to-air 913/1000 after 700K.</p>")
    body = (intro + "<h2>Evaluation</h2>" + html_table(metrics["runs"], ["run", "stage", "algo", "scenario", "init",
                                                                          "steps", *keys, "enemy_hit_vs_rules"])
            + "<h2>Baselines</h2>" + html_table(base_rows, ["scenario", "pilot", *keys])
            + "<h2>Training: smoothed enemy hit at equal agent-steps</h2>"
            + html_table(metrics["runs"], ["run", "stage", "init", *marks]))
    (out / "report.html").write_text(html_page("Tactical CGF: BC and PPO vs the rule-based F-16s", body, images,
                                               metrics))
    return out / "report.html"


def eval_tactical(runs: list[Path], output: Path, episodes: int = 100, seed: int = HELD_OUT_SEED,
                  smoothing: int = 20, deterministic: bool = False, overwrite: bool = False) -> dict:
    """Evaluate, then write ``report.html``, ``metrics.json`` and the PNGs into ``output``."""
    check_output(output, overwrite, inputs=runs)  # before the evaluation, not after it
    metrics = evaluate(runs, episodes, seed, smoothing, deterministic)
    with staged_output(output, overwrite, inputs=runs) as out:
        out.mkdir(parents=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        write_report(metrics, out)
    return metrics
