"""The QuadRoom evaluation protocol: which seeds train, validate and test, and closed-loop flights of a policy.

Episodes run in lockstep over a pool of envs so the policy sees one batch per
tick. Training flies seeds below :data:`HELD_OUT_SEED`; the evaluations during
training (the learning curves, and the choice of the run's kept policy) fly seeds
from :data:`HELD_OUT_SEED`, and ``eval policy`` flies seeds from :data:`TEST_SEED`,
which no training run has seen or been chosen on. An episode ends in success,
collision or timeout (the env's ``max_steps``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mghdata.quadroom.env import QuadRoomEnv

HELD_OUT_SEED = 1_000_000_000
"""First seed of the evaluations during training (validation); training episodes draw seeds below it."""
TEST_SEED = 1_500_000_000
"""First seed of ``eval policy`` (test): unseen by training and by the choice of the kept policy."""
_POOL = 25


def fly_policy(policy: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray], episodes: int = 50,
               seed: int = TEST_SEED, max_steps: int = 100, image_size: int = 64) -> dict:
    """Fly ``policy(images, states, goals) -> actions`` for ``episodes`` episodes; success, collision, time."""
    envs = [QuadRoomEnv(image_size=image_size, max_steps=max_steps) for _ in range(min(episodes, _POOL))]
    dt = 1.0 / envs[0].sim.control_rate_hz
    outcomes: list[dict] = []
    for wave in range(0, episodes, len(envs)):
        active = envs[: min(len(envs), episodes - wave)]
        obs = [env.reset(seed=seed + wave + i)[0] for i, env in enumerate(active)]
        running = list(range(len(active)))
        steps = [0] * len(active)
        results: list[dict | None] = [None] * len(active)
        while running:
            images = np.stack([obs[i]["observation"]["image"] for i in running])
            states = np.stack([obs[i]["observation"]["state"] for i in running])
            goals = np.stack([obs[i]["desired_goal"] for i in running])
            actions = policy(images, states, goals)
            still = []
            for i, action in zip(running, actions):
                obs[i], _, terminated, truncated, info = active[i].step(action)
                steps[i] += 1
                if terminated or truncated:
                    results[i] = {"seed": seed + wave + i, "success": bool(info["is_success"]),
                                  "collision": bool(info["collision"]), "steps": steps[i]}
                else:
                    still.append(i)
            running = still
        outcomes += results
    return summarise(outcomes, dt)


def summarise(outcomes: list[dict], dt: float) -> dict:
    success = np.array([o["success"] for o in outcomes])
    collision = np.array([o["collision"] for o in outcomes])
    times = [o["steps"] * dt for o in outcomes if o["success"]]
    return {"episodes": len(outcomes), "success_rate": float(success.mean()),
            "collision_rate": float(collision.mean()), "timeout_rate": float((~success & ~collision).mean()),
            "time_to_target_s": float(np.mean(times)) if times else None, "outcomes": outcomes}
