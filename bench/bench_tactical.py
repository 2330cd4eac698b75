"""Tactical simulator: agent-steps per second on one core, and episode outcomes of the rule-based F-16s.

Parts:
  speed     agent-steps/s (one agent acting once = one agent-step; rule-driven entities are extra work
            on top): the PettingZoo env (one scenario), and TacticalVecEnv at batch sizes 1..1024, with
            random agents and with the rule-based expert flying them. Goal: >= 20,000 vectorised.
  outcomes  --episodes first episodes per scenario, vectorised, of the rule-based F-16s (F16Rules, the
            expert) and of a uniformly random masked policy against the rule-based enemy: mean enemy-hit
            and own-hit (summed over agents, paper §5.3) and win / draw / loss / timeout rates.

Usage: python bench/bench_tactical.py [--part speed|outcomes|all] [--episodes 1000] [--seconds 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import RESULTS, pin_to_one_core, report
from mghdata import tactical
from mghdata.tactical.vec_env import TacticalVecEnv, first_episodes

SCENARIOS = ("a2a-3v3", "a2g-3v3", "a2g-3v2")
PAPER_MAX = {"a2a-3v3": 1000, "a2g-3v3": 1000, "a2g-3v2": 600}


def pettingzoo_rate(scenario: str, seconds: float) -> float:
    env = tactical.parallel_env(scenario=scenario)
    obs, _ = env.reset(seed=0)
    for agent in env.possible_agents:
        env.action_space(agent).seed(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if not env.agents:
            obs, _ = env.reset()
        actions = {a: env.action_space(a).sample(mask=obs[a]["action_mask"]) for a in env.agents}
        obs, *_ = env.step(actions)
        steps += len(actions)
    return steps / (time.perf_counter() - start)


def vec_rate(scenario: str, num_envs: int, policy: str, seconds: float) -> float:
    env = TacticalVecEnv(scenario, num_envs)
    _, mask, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        action = env.rule_actions() if policy == "rules" else env.random_actions(rng, mask)
        _, mask, *_ = env.step(*action)
        steps += num_envs * len(env.agents)
    return steps / (time.perf_counter() - start)


def speed(seconds: float) -> list[dict]:
    rows = []
    for scenario in ("a2a-3v3", "a2g-3v3"):
        rows.append({"part": "speed", "what": "PettingZoo parallel_env, random masked", "scenario": scenario,
                     "envs": 1, "agent_steps_per_s": pettingzoo_rate(scenario, seconds)})
        for num_envs in (1, 64, 256, 1024):
            rows.append({"part": "speed", "what": "TacticalVecEnv, random masked", "scenario": scenario,
                         "envs": num_envs, "agent_steps_per_s": vec_rate(scenario, num_envs, "random", seconds)})
        rows.append({"part": "speed", "what": "TacticalVecEnv, rule-based agents", "scenario": scenario,
                     "envs": 256, "agent_steps_per_s": vec_rate(scenario, 256, "rules", seconds)})
    return rows


def outcomes(episodes: int) -> list[dict]:
    rows = []
    for scenario in SCENARIOS:
        for policy in ("rules", "random"):
            start = time.perf_counter()
            out = first_episodes(TacticalVecEnv(scenario, episodes), policy, seed=0)
            n = len(out["enemy_hit"])
            rate = {k: float(np.mean(out["outcome"] == k)) for k in ("win", "draw", "loss", "timeout")}
            rows.append({"part": "outcomes", "scenario": scenario,
                         "agents": "F16Rules (expert)" if policy == "rules" else "random masked",
                         "episodes": n, "enemy_hit": float(out["enemy_hit"].mean()),
                         "enemy_hit_sem": float(out["enemy_hit"].std(ddof=1) / np.sqrt(n)),
                         "paper_max": PAPER_MAX[scenario], "own_hit": float(out["own_hit"].mean()),
                         **rate, "mean_length": float(out["length"].mean()),
                         "wall_s": time.perf_counter() - start})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("speed", "outcomes", "all"), default="all")
    parser.add_argument("--episodes", type=int, default=1000, help="first episodes per scenario and policy")
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per speed row")
    args = parser.parse_args()
    core = pin_to_one_core()
    notes = {"core": core, "target": ">= 20,000 agent-steps/s vectorised on one core",
             "agent_step": "one intelligent entity acting once; rule-driven entities are simulated on top",
             "outcomes": "agents vs the scenario's rule-based enemy; hits summed over agents (paper §5.3)"}
    parts = {}
    if args.part in ("speed", "all"):
        report("tactical_speed", speed(args.seconds), notes)
        parts["speed"] = json.loads((RESULTS / "tactical_speed.json").read_text())
    if args.part in ("outcomes", "all"):
        report("tactical_outcomes", outcomes(args.episodes), notes)
        parts["outcomes"] = json.loads((RESULTS / "tactical_outcomes.json").read_text())
    (RESULTS / "tactical.json").write_text(json.dumps(parts, indent=2))
    print(f"-> {RESULTS / 'tactical.json'}")

if __name__ == "__main__":
    main()
