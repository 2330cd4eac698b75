"""PPO training throughput on a tactical scenario with 1, 2 and 4 rollout workers (Ray actors).

The same total number of scenarios (``--num-envs``, split over the workers) and the same
updates (the paper's 4,000 agent-steps, 50 epochs) for every worker count, so the batches are
alike and only where rollouts run changes. 1 worker collects in this process (no Ray); 2 and 4
are local Ray actors, started once before the clock runs (the learner always updates here).
Figures: agent-steps/s of collection alone and of training as a whole (collection + update).

Usage: python bench/bench_ppo_workers.py [--workers 1,2,4] [--updates 4] [--scenario a2g-3v2] [--num-envs 16]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import report
from train.ppo import PPOConfig, train


def measure(scenario: str, workers: int, updates: int, num_envs: int, algo: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = PPOConfig(output=str(Path(tmp) / "run"), scenario=scenario, algo=algo, workers=workers,
                        num_envs=num_envs, steps=4000 * (updates + 1), checkpoint_every=10**6)
        started = time.perf_counter()
        run = train(cfg, progress=False)
        wall = time.perf_counter() - started
        all_rows = [json.loads(x) for x in (run / "updates.jsonl").read_text().splitlines()]
    rows = all_rows[1:]
    steps = all_rows[-1]["steps"] - all_rows[0]["steps"]
    collect = sum(r["collect_s"] for r in rows)
    update = sum(r["update_s"] for r in rows)
    return {"workers": workers, "algo": algo, "envs": num_envs, "updates_timed": len(rows),
            "collect_agent_steps_per_s": steps / collect, "train_agent_steps_per_s": steps / (collect + update),
            "update_s_mean": update / len(rows), "wall_s_incl_start": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", default="1,2,4")
    parser.add_argument("--updates", type=int, default=4, help="timed updates (after one untimed warm-up)")
    parser.add_argument("--scenario", default="a2g-3v2")
    parser.add_argument("--algo", default="four-worker")
    parser.add_argument("--num-envs", type=int, default=16)
    args = parser.parse_args()
    rows = [measure(args.scenario, int(w), args.updates, args.num_envs, args.algo) for w in args.workers.split(",")]
    base = rows[0]["collect_agent_steps_per_s"]
    for r in rows:
        r["collect_speedup"] = float(np.round(r["collect_agent_steps_per_s"] / base, 2))
    report("ppo_workers", rows, {"scenario": args.scenario, "update_every": 4000, "epochs": 50})


if __name__ == "__main__":
    main()
