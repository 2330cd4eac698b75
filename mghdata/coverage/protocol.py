"""The coverage test protocol (Li et al. ``main_test.py``; dissertation §5.5): one fixed user trace, the env
reset, ``warmup`` steps flown but not scored (the UAVs leave their start layout), then ``steps`` scored steps,
every user's SINR kept at every one. Learners act deterministically (argmax; ADQN greedily).

The original resets every 2,000 steps and so replays one 2,000-step segment of its trace five times;
here one segment is flown once, which scores the same steps.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mghdata.coverage.env import CoverageEnv

TEST_TRACE_SEED = 2020
"""The one user movement trace every coverage test flies."""
WARMUP_STEPS = 500
"""Steps flown after the reset before scoring starts (Li et al. main_test.py)."""
TEST_STEPS = 2000
"""Scored steps (Li et al. main_test.py: 2,000 per block)."""

CoveragePilot = Callable[[np.ndarray, CoverageEnv], int]
"""Maps an observation (and the env, for baselines that plan on it) to a joint action."""


def test_env(settings: dict, warmup: int = WARMUP_STEPS, steps: int = TEST_STEPS) -> CoverageEnv:
    """The test env of ``settings`` (``CoverageEnv`` keywords): the fixed trace, one episode of warmup + steps."""
    return CoverageEnv(fixed_trace_seed=TEST_TRACE_SEED, trace_steps=warmup + steps, **settings)


def fly_test(env: CoverageEnv, act: CoveragePilot, seed: int, warmup: int = WARMUP_STEPS) -> np.ndarray:
    """One test: every user's SINR at every scored step, shape (steps, users)."""
    obs, _ = env.reset(seed=seed)
    sinr, truncated, step = [], False, 0
    while not truncated:
        obs, _, _, truncated, info = env.step(act(obs, env))
        step += 1
        if step > warmup:
            sinr.append(info["sinr_db"])
    return np.array(sinr)
