"""``mghdata/Coverage-v0``: UAV base stations following mobile users (dissertation ``002_…``, ch. 4–5).

``preset`` picks the environment (:data:`~mghdata.coverage.sim.PRESETS`): ``li2019``, the original
code's (Li et al. 2019: 2-cell moves, the freeze rule, handover with hysteresis, integer user cells,
the running RPGM generator, (n_uavs + 1) association grids, reward max(meanSINR/20 - newOutages/users,
-1)), or ``dissertation``, the dissertation's text read literally (two occupancy grids, reward = mean
SINR in dB). Action: one ``Discrete(5**n)`` joint move, UAV i being base-5 digit i of the index, each
digit one of stay / +x / -x / +y / -y (§4.2; the original numbers them differently, an equivalent
relabelling). Episodes truncate after ``episode_steps`` (200); nothing terminates them.

``fixed_trace_seed`` makes the test environment of §5.5: every reset replays one user movement
trace (shadowing still varies with the env's seed). ``info`` carries every user's SINR, the
outage and new-outage counts and both position sets.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mghdata.coverage.li2019 import Li2019Mobility, gradient_moves
from mghdata.coverage.sim import (
    PRESETS,
    CoverageConfig,
    CoverageSim,
    decode_joint_action,
    encode_joint_action,
    oracle_moves,
    rpgm_trace,
)

DEFAULT_PRESET = "li2019"


class CoverageEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: CoverageConfig | None = None, *, preset: str = DEFAULT_PRESET,
                 fixed_trace_seed: int | None = None, trace_steps: int | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        """``config`` (else the ``preset``) with ``overrides`` (any CoverageConfig field); ``trace_steps``: the
        fixed trace's length (default one episode)."""
        known = {f.name for f in fields(CoverageConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(f"unknown coverage settings: {', '.join(unknown)}")
        if config is None and preset not in PRESETS:
            raise ValueError(f"unknown coverage preset {preset!r}; choose from {', '.join(PRESETS)}")
        self.cfg = replace(config or CoverageConfig.preset(preset), **overrides)
        self.render_mode = render_mode
        self.sim = CoverageSim(self.cfg)
        n, channels = self.cfg.grid_size, 2 if self.cfg.observation == "occupancy" else self.cfg.n_uavs + 1
        high = 1.0 if self.cfg.observation == "occupancy" else float(self.cfg.n_users)
        self.observation_space = spaces.Box(0.0, high, (channels, n, n), np.float32)
        self.action_space = spaces.Discrete(5 ** self.cfg.n_uavs)
        self._fixed_trace = None if fixed_trace_seed is None else fixed_trace(
            self.cfg, fixed_trace_seed, (trace_steps or self.cfg.episode_steps) + 1)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        # A seeded reset restarts Li et al.'s user generator (gymnasium's contract: the same seed, the same
        # episode); unseeded resets let it run on across episodes, as the original's does.
        self.sim.reset(self.np_random, self._fixed_trace, restart=seed is not None)
        return self.sim.observation(), self._info(self.sim.reported)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        sinr = self.sim.step(decode_joint_action(int(action), self.cfg.n_uavs))
        info = self._info(sinr)
        mean = float(sinr.mean())
        if self.cfg.reward == "li2019":
            reward = max(mean / 20.0 - self.sim.new_outages / self.cfg.n_users, -1.0)
        elif self.cfg.reward == "fork":
            reward = max(mean / 40.0, -1.0)
        else:
            reward = mean
        limit = self.cfg.episode_steps if self._fixed_trace is None else len(self._fixed_trace) - 1
        return self.sim.observation(), reward, False, self.sim.t >= limit, info

    def oracle_action(self) -> int:
        """The oracle's joint action for this step (:func:`~mghdata.coverage.sim.oracle_moves`)."""
        return int(encode_joint_action(oracle_moves(self.sim.uavs, self.sim.next_users, self.cfg)))

    def gradient_action(self) -> int:
        """The original's gradient baseline (the paper's greedy, :func:`~mghdata.coverage.li2019.gradient_moves`)."""
        moves = gradient_moves(self.sim.uavs, self.sim.next_users, self.sim.lookahead_sinr())
        return int(encode_joint_action(moves))

    def _info(self, sinr: np.ndarray) -> dict:
        return {"sinr_db": sinr, "mean_sinr_db": float(sinr.mean()),
                "outages": int((sinr <= self.cfg.outage_sinr_db).sum()), "new_outages": self.sim.new_outages,
                "uavs": self.sim.uavs.copy(), "users": self.sim.users.copy()}

    def render(self) -> np.ndarray | None:
        """RGB image of the arena: users white, UAVs red (one pixel per cell, scaled up 4x)."""
        if self.render_mode != "rgb_array":
            return None
        n = self.cfg.grid_size
        image = np.zeros((n, n, 3), dtype=np.uint8)
        users = np.clip(np.rint(self.sim.users).astype(np.int64), 0, n - 1)
        image[users[:, 0], users[:, 1]] = 255
        image[self.sim.uavs[:, 0], self.sim.uavs[:, 1]] = (255, 40, 40)
        return np.repeat(np.repeat(image.transpose(1, 0, 2)[::-1], 4, axis=0), 4, axis=1)


def fixed_trace(cfg: CoverageConfig, seed: int, steps: int) -> np.ndarray:
    """One user movement trace (steps, users, 2) from ``seed``, made by the preset's mobility model."""
    rng = np.random.default_rng(seed)
    if cfg.mobility == "li2019":
        return Li2019Mobility(rng, (cfg.users_per_group,) * cfg.n_uavs, cfg.grid_size, cfg.group_speed,
                              cfg.aggregation).trace(steps)
    return rpgm_trace(cfg, rng, steps)
