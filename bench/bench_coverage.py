"""UAV coverage: env speed, training wall time per algorithm, and the dissertation's results with our code.

Parts:
  env    Coverage-v0 steps per second: one env, and gymnasium's Sync/Async vector envs of 16.
  signal How much return a UAV's step toward its users is worth under a random policy (li2019): the
         learning signal the learners have to find (docs/coverage-li2019.md, "Learning").
  study  Train every learner setting (SETTINGS: A2C, A3C, ADQN with Table 5.1, and each with --encoder groups)
         for --episodes (default 1000 x 200 steps) with --seeds seeds each (default 10, the dissertation's),
         as Ray tasks (local processes, --parallel at once, or a cluster with --ray-address), then
         `eval coverage` with the baselines (gradient, oracle, static, random) on the test protocol; prints
         median and mean SINR, outage at 0 dB, gain over gradient (the paper's greedy) and training time per
         setting (dissertation: greedy -3.00, A3C 2.15, A2C 4.40, ADQN 6.63 dB; outage greedy 80 %, ADQN 18 %).
         Resumable: run it again and finished runs are kept, stopped ones go on from their last checkpoint.

Usage: python bench/bench_coverage.py [--part env|signal|study|all] [--seeds 10] [--settings a2c,a2c-groups]
       [--episodes 1000] [--parallel 2] [--ray-address HOST:PORT] [--out runs/bench-coverage]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym

import mghdata  # noqa: F401  (registers the envs)
from _common import report
from eval.coverage import PAPER_MEDIAN_DB, eval_coverage
from eval.coverage_study import SETTINGS, train_all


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


def move_signal(episodes: int, horizon: int = 30) -> list[dict]:
    """Under a uniformly random policy, how much discounted return (gamma 0.9) a UAV's step toward its users'
    centroid is worth: the regression slope of the return on the step's unit dot product, and the correlation."""
    import numpy as np
    import torch

    from mghdata.coverage.env import CoverageEnv
    from mghdata.coverage.sim import MOVES, decode_joint_action
    from train.coverage_encoder import GroupFeatures

    env, rng = CoverageEnv(preset="li2019"), np.random.default_rng(0)
    encoder = GroupFeatures(env.cfg.n_uavs, env.cfg.grid_size)
    toward, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        dots, rewards = [], []
        for _ in range(env.cfg.episode_steps):
            offset = encoder(torch.as_tensor(obs)[None])[0, :, 2:4].numpy()
            action = int(rng.integers(env.action_space.n))
            unit = offset / (np.linalg.norm(offset, axis=1, keepdims=True) + 1e-9)
            dots.append((MOVES[decode_joint_action(action, env.cfg.n_uavs)] * unit).sum(1))
            obs, reward, *_ = env.step(action)
            rewards.append(reward)
        discounted = np.zeros(len(rewards))
        for t in reversed(range(len(rewards))):
            discounted[t] = rewards[t] + 0.9 * (discounted[t + 1] if t + 1 < len(rewards) else 0.0)
        toward += dots[:-horizon]
        returns += list(discounted[:-horizon])
    toward, returns = np.array(toward), np.array(returns)
    return [{"uav": i, "samples": len(returns),
             "return_per_step_toward": float(np.polyfit(toward[:, i], returns, 1)[0]),
             "correlation": float(np.corrcoef(toward[:, i], returns)[0, 1]), "return_std": float(returns.std())}
            for i in range(toward.shape[1])]


def study(seeds: int, episodes: int, out: Path, names: list[str], ray_address: str | None, parallel: int,
          baseline_runs: int) -> list[dict]:
    runs = train_all({n: SETTINGS[n] for n in names}, seeds, episodes, out, ray_address, parallel)
    metrics = eval_coverage(runs, out / "report", baseline_runs=baseline_runs, overwrite=True)
    rows = []
    for r in metrics["table"]:
        rows.append({"algorithm": r["algorithm"], "seeds": r["seeds"],
                     "median_sinr_db": f"{r['median_sinr_db']:.2f} ± {r['median_sinr_db_std']:.2f}",
                     "paper_median_db": PAPER_MEDIAN_DB.get(r["algorithm"], "-"),
                     "mean_sinr_db": round(r["mean_sinr_db"], 2), "outage_0db": f"{r['outage_share']:.0%}",
                     "gain_over_gradient_db": round(r["median_gain_over_gradient_db"], 2),
                     "train_min": f"{r['train_time_s'] / 60:.1f} ± {r['train_time_s_std'] / 60:.1f}"
                     if "train_time_s" in r else "-",
                     "params_M": f"{r['model_parameters'] / 1e6:.2f} / {r['training_parameters'] / 1e6:.1f}"
                     if "model_parameters" in r else "-"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("env", "signal", "study", "all"), default="all")
    parser.add_argument("--steps", type=int, default=4000, help="env part: steps per measurement")
    parser.add_argument("--seeds", type=int, default=10, help="study: seeds per setting (the dissertation's 10)")
    parser.add_argument("--episodes", type=int, default=1000, help="study: training episodes per run")
    parser.add_argument("--settings", default=",".join(SETTINGS), help=f"study: any of {', '.join(SETTINGS)}")
    parser.add_argument("--ray-address", default=None, help="study: run on this Ray cluster (default: local)")
    parser.add_argument("--parallel", type=int, default=2, help="study: local runs at once (default 2)")
    parser.add_argument("--baseline-runs", type=int, default=10, help="study: test flights per baseline")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-coverage"),
                        help="study: run folders (finished runs are kept, stopped ones resumed) and the report")
    args = parser.parse_args()
    if args.part in ("env", "all"):
        report("coverage_env", env_speed(args.steps))
    if args.part in ("signal", "all"):
        report("coverage_move_signal", move_signal(30))
    if args.part in ("study", "all"):
        names = args.settings.split(",")
        unknown = sorted(set(names) - set(SETTINGS))
        if unknown:
            parser.error(f"unknown settings {', '.join(unknown)}; choose from {', '.join(SETTINGS)}")
        rows = study(args.seeds, args.episodes, args.out, names, args.ray_address, args.parallel, args.baseline_runs)
        report("coverage_study", rows, {"episodes": args.episodes, "seeds": args.seeds, "settings": names,
                                        "ray_address": args.ray_address, "parallel": args.parallel,
                                        "report": str(args.out / "report" / "report.html")})
        print(json.dumps({"report": str(args.out / "report" / "report.html")}))


if __name__ == "__main__":
    main()
