"""``mghdata/Coverage-v0``: UAV base stations following mobile users (dissertation ``002_…``, ch. 4–5).

Observation: two occupancy grids (UAVs, users), float32 (2, N, N), 1 where
occupied (§4.1). Action: one ``Discrete(5**n)`` joint move, UAV i being base-5
digit i of the index, each digit one of stay / +x / -x / +y / -y (§4.2). Reward:
the mean user SINR in dB (eq. 5.1, the dissertation's); ``reward="li2019"``
gives the original's ``max(meanSINR/20 - outages/users, -1)``. Episodes truncate
after ``episode_steps`` (200); nothing terminates them.

``fixed_trace_seed`` makes the test environment of §5.5: every reset replays
one user movement trace (shadowing still varies with the env's seed).
``info`` carries every user's SINR, the outage count and both position sets.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mghdata.coverage.sim import (
    CoverageConfig,
    CoverageSim,
    decode_joint_action,
    encode_joint_action,
    greedy_moves,
    rpgm_trace,
)

REWARDS = ("sinr", "li2019")


class CoverageEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: CoverageConfig | None = None, *, reward: str = "sinr",
                 fixed_trace_seed: int | None = None, render_mode: str | None = None, **overrides: Any) -> None:
        known = {f.name for f in fields(CoverageConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(f"unknown coverage settings: {', '.join(unknown)}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.cfg = replace(config or CoverageConfig(), **overrides)
        self.reward_kind = reward
        self.render_mode = render_mode
        self.sim = CoverageSim(self.cfg)
        n = self.cfg.grid_size
        self.observation_space = spaces.Box(0.0, 1.0, (2, n, n), np.float32)
        self.action_space = spaces.Discrete(5 ** self.cfg.n_uavs)
        self._fixed_trace = None if fixed_trace_seed is None else rpgm_trace(
            self.cfg, np.random.default_rng(fixed_trace_seed), self.cfg.episode_steps + 1)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.sim.reset(self.np_random, self._fixed_trace)
        return self.sim.occupancy(), self._info(self.sim.sinr())

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        sinr = self.sim.step(decode_joint_action(int(action), self.cfg.n_uavs))
        info = self._info(sinr)
        if self.reward_kind == "sinr":
            reward = float(sinr.mean())
        else:
            reward = max(float(sinr.mean()) / 20.0 - info["outages"] / self.cfg.n_users, -1.0)
        truncated = self.sim.t >= self.cfg.episode_steps
        return self.sim.occupancy(), reward, False, truncated, info

    def greedy_action(self, formation: bool = False) -> int:
        """The greedy baseline's joint action for the current step (see ``greedy_moves``)."""
        return int(encode_joint_action(greedy_moves(self.sim.uavs, self.sim.next_users, self.cfg, formation)))

    def _info(self, sinr: np.ndarray) -> dict:
        return {"sinr_db": sinr, "mean_sinr_db": float(sinr.mean()),
                "outages": int((sinr <= self.cfg.outage_sinr_db).sum()),
                "uavs": self.sim.uavs.copy(), "users": self.sim.users.copy()}

    def render(self) -> np.ndarray | None:
        """RGB image of the arena: users white, UAVs red (one pixel per cell, scaled up 4x)."""
        if self.render_mode != "rgb_array":
            return None
        grids = self.sim.occupancy()
        image = np.zeros((*grids.shape[1:], 3), dtype=np.uint8)
        image[grids[1] > 0] = 255
        image[grids[0] > 0] = (255, 40, 40)
        return np.repeat(np.repeat(image.transpose(1, 0, 2)[::-1], 4, axis=0), 4, axis=1)
