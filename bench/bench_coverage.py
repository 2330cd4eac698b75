"""UAV coverage: env speed, training wall time per algorithm, and the dissertation's results with our code.

Parts:
  env    Coverage-v0 steps per second: one env, and gymnasium's Sync/Async vector envs of 16.
  study  Train A2C, A3C and ADQN for --episodes (default 1000 x 200 steps, Table 5.1 settings) with
         --seeds seeds each, then `eval coverage` with the baselines (gradient, oracle, static, random) on
         the test protocol; prints median SINR, outage at 0 dB, gain over gradient (the paper's greedy) and
         training time per algorithm (dissertation: greedy -3.00, A3C 2.15, A2C 4.40, ADQN 6.63 dB; outage
         greedy 80 %, ADQN 18 %).

Usage: python bench/bench_coverage.py [--part env|study|all] [--seeds 3] [--episodes 1000] [--out runs/bench-coverage]
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from pathlib import Path

import gymnasium as gym

import mghdata  # noqa: F401  (registers the envs)
from _common import report
from eval.coverage import eval_coverage
from train.discrete import RLConfig

PAPER_MEDIANS = {"gradient": -3.00, "a3c": 2.15, "a2c": 4.40, "adqn": 6.63}


def env_speed(steps: int) -> list[dict]:
    rows = []
    env = gym.make("mghdata/Coverage-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, _, truncated, _ = env.step(env.action_space.sample())
        if truncated:
            env.reset()
    rows.append({"what": "Coverage-v0, one env", "envs": 1, "steps_per_s": steps / (time.perf_counter() - start)})
    for kind in ("sync", "async"):
        cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
        vec = cls([lambda: gym.make("mghdata/Coverage-v0") for _ in range(16)])
        vec.reset(seed=0)
        vec.action_space.seed(0)
        start = time.perf_counter()
        for _ in range(steps // 16):
            vec.step(vec.action_space.sample())
        rate = (steps // 16) * 16 / (time.perf_counter() - start)
        vec.close()
        rows.append({"what": f"Coverage-v0, {kind} vector env", "envs": 16, "steps_per_s": rate})
    return rows


def study(seeds: int, episodes: int, out: Path, algos: list[str], backend: str) -> list[dict]:
    runs = []
    for algo in algos:
        for seed in range(seeds):
            run = out / f"{algo}-seed{seed}"
            if not (run / "summary.json").exists():
                cfg = RLConfig(algo=algo, output=str(run), episodes=episodes, seed=seed, backend=backend)
                importlib.import_module(f"train.{algo}").train(cfg, overwrite=True)
            runs.append(run)
    metrics = eval_coverage(runs, out / "report", overwrite=True)
    rows = []
    for r in metrics["table"]:
        rows.append({"algorithm": r["algorithm"], "seeds": r["seeds"],
                     "median_sinr_db": f"{r['median_sinr_db']:.2f} ± {r['median_sinr_db_std']:.2f}",
                     "paper_median_db": PAPER_MEDIANS.get(r["algorithm"], "-"),
                     "mean_sinr_db": round(r["mean_sinr_db"], 2), "outage_0db": f"{r['outage_share']:.0%}",
                     "gain_over_gradient_db": round(r["median_gain_over_gradient_db"], 2),
                     "train_min": f"{r['train_time_s'] / 60:.1f} ± {r['train_time_s_std'] / 60:.1f}"
                     if "train_time_s" in r else "-",
                     "params_M": f"{r['model_parameters'] / 1e6:.2f} / {r['training_parameters'] / 1e6:.1f}"
                     if "model_parameters" in r else "-"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("env", "study", "all"), default="all")
    parser.add_argument("--steps", type=int, default=4000, help="env part: steps per measurement")
    parser.add_argument("--seeds", type=int, default=3, help="study: seeds per algorithm (the dissertation: 10)")
    parser.add_argument("--episodes", type=int, default=1000, help="study: training episodes per run")
    parser.add_argument("--algos", default="a2c,a3c,adqn")
    parser.add_argument("--backend", default="threads", help="study: a3c/adqn workers, threads or ray")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-coverage"),
                        help="study: run folders (finished runs are reused) and the report")
    args = parser.parse_args()
    if args.part in ("env", "all"):
        report("coverage_env", env_speed(args.steps))
    if args.part in ("study", "all"):
        rows = study(args.seeds, args.episodes, args.out, args.algos.split(","), args.backend)
        report("coverage_study", rows, {"episodes": args.episodes, "seeds": args.seeds, "backend": args.backend,
                                        "report": str(args.out / "report" / "report.html")})
        print(json.dumps({"report": str(args.out / "report" / "report.html")}))


if __name__ == "__main__":
    main()
