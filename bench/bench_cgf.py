"""The paper's CGF comparison in our simulator (``001_…`` Figures 6 and 8), one command.

Steps (each skipped when its output is already in ``--work``, so a cut run resumes):
  1. record the rule-based F-16 on a2g-3v2 from random starts (``--episodes``, pictures off) and
     convert it to the LeRobot BC view;
  2. behaviour-clone it with the four-worker heads (the paper clones with four-worker PPO);
  3. train PPO for ``--steps`` agent-steps from constant starts: BC+RL (four-worker from the BC
     policy), RL-only four-worker and RL-only hybrid (both from scratch);
  4. with ``--transfer`` (Figure 7): four-worker PPO on a2a-3v3 from scratch and from the a2g
     BC+RL policy (inputs and actions mapped by name; the paper: 913/1000 after 700K);
  5. ``eval tactical`` on all of them and the BC policy: held-out engagements, training curves.

Paper, 3-2 air-to-ground: RL-only 513/600 enemy hit after 140K steps; BC starts at 400 and BC+RL
reaches 590/600 after 400K. Goal here: BC+RL >= 590 within 200K and above RL-only at every step count.

Usage: python bench/bench_cgf.py [--steps 200000] [--episodes 200] [--work bench/results/cgf] [--seed 0] [--transfer]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _common import RESULTS, report
from eval.tactical import eval_tactical
from mghdata.lerobot.bridge import tactical_to_lerobot
from mghdata.tactical.log import record_tactical
from train.bc import BCConfig
from train.bc import train as train_bc
from train.ppo import PPOConfig
from train.ppo import train as train_ppo

SCENARIO = "a2g-3v2"


def _timed(label: str, timings: dict, fn, *args, **kwargs):  # noqa: ANN001, ANN202 - a thin stopwatch
    started = time.perf_counter()
    out = fn(*args, **kwargs)
    timings[label] = round(time.perf_counter() - started, 1)
    print(f"{label}: {timings[label]:.0f} s")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--episodes", type=int, default=200, help="rule-based engagements to clone")
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--work", type=Path, default=RESULTS / "cgf")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--transfer", action="store_true", help="also a2a-3v3 from scratch vs from the a2g policy")
    args = parser.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    log, dataset, bc = work / "rules-a2g.mcap", work / "cgf-a2g", work / "bc-a2g"
    if not dataset.exists():
        _timed("record", timings, record_tactical, SCENARIO, log, args.episodes, "rules", seed=args.seed + 1,
               random_start=True, image_every=0, progress=False)
        _timed("convert", timings, tactical_to_lerobot, log, dataset, progress=False)
    if not (bc / "summary.json").exists():
        _timed("bc", timings, train_bc, BCConfig(dataset=str(dataset), output=str(bc), seed=args.seed),
               overwrite=True, progress=False)
    runs = {"bc+rl four-worker": PPOConfig(output=str(work / "ppo-a2g-bc"), scenario=SCENARIO, algo="four-worker",
                                           init=str(bc), steps=args.steps, seed=args.seed),
            "rl four-worker": PPOConfig(output=str(work / "ppo-a2g-4w"), scenario=SCENARIO, algo="four-worker",
                                        steps=args.steps, seed=args.seed),
            "rl hybrid": PPOConfig(output=str(work / "ppo-a2g-hybrid"), scenario=SCENARIO, algo="hybrid",
                                   steps=args.steps, seed=args.seed)}
    if args.transfer:
        runs["a2a rl four-worker"] = PPOConfig(output=str(work / "ppo-a2a"), scenario="a2a-3v3",
                                               algo="four-worker", steps=args.steps, seed=args.seed)
        runs["a2a from a2g bc+rl"] = PPOConfig(output=str(work / "ppo-a2a-transfer"), scenario="a2a-3v3",
                                               algo="four-worker", init=runs["bc+rl four-worker"].output,
                                               steps=args.steps, seed=args.seed)
    for label, cfg in runs.items():
        if not (Path(cfg.output) / "summary.json").exists() or \
                json.loads((Path(cfg.output) / "summary.json").read_text())["steps"] < args.steps:
            _timed(label, timings, train_ppo, cfg, overwrite=True, progress=True)
    paths = [Path(c.output) for c in runs.values()] + [bc]
    metrics = _timed("eval", timings, eval_tactical, paths, work / "report", episodes=args.eval_episodes,
                     overwrite=True)
    rows = []
    for label, r in zip([*runs, "bc only"], metrics["runs"]):
        summary = json.loads((Path(r["path"]) / "summary.json").read_text())
        rows.append({"run": label, "eval_enemy_hit": round(r["enemy_hit"], 1), "eval_own_hit": round(r["own_hit"], 1),
                     "eval_win_rate": round(r["win_rate"], 3),
                     "train_enemy_hit_last": summary.get("final_enemy_hit", float("nan")),
                     **{k: (None if v is None else round(v, 1)) for k, v in r.items() if k.startswith("enemy_hit@")}})
    for scenario, base in metrics["baselines"].items():
        rules = base["rules"]
        rows.append({"run": f"rules (expert) {scenario}", "eval_enemy_hit": round(rules["enemy_hit"], 1),
                     "eval_own_hit": round(rules["own_hit"], 1), "eval_win_rate": round(rules["win_rate"], 3)})
    keys = list(rows[0])
    report("cgf", [{k: row.get(k, "") for k in keys} for row in rows],
           {"steps": args.steps, "timings_s": timings, "report": str(work / "report" / "report.html")})


if __name__ == "__main__":
    main()
