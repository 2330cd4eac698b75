"""Hindsight Experience Replay: relabel the goals of sampled transitions (Andrychowicz et al. 2017).

Works on any replay storage that keeps, per transition, the achieved goal of its
next observation and the bounds of its episode — real and generated
trajectories alike. A sampled transition keeps its own goal with probability
``1 / (k + 1)``; otherwise its goal becomes a goal achieved later in the same
episode (``future``), at its end (``final``) or anywhere in it (``episode``).
Rewards (and success) are then recomputed by the env's vectorised
``compute_reward``, so relabelled data is labelled exactly as real data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

STRATEGIES = ("future", "final", "episode")


@dataclass(frozen=True)
class HerConfig:
    strategy: str = "future"
    """future (the paper's best), final or episode."""
    k: int = 4
    """Relabelled goals per real one: a transition is relabelled with probability k / (k + 1)."""

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"HER strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.k < 0:
            raise ValueError("HER k must be >= 0")


def relabel(rows: np.ndarray, episode_start: np.ndarray, episode_end: np.ndarray, next_achieved: np.ndarray,
            desired: np.ndarray, cfg: HerConfig, rng: np.random.Generator,
            compute_reward: Callable[[np.ndarray, np.ndarray, dict], np.ndarray]) -> dict[str, np.ndarray]:
    """Goals and rewards for the transitions ``rows`` of a buffer, some relabelled.

    ``episode_start[i]``/``episode_end[i]`` bound transition i's episode
    (``start <= i < end``); ``next_achieved[i]`` is the goal its next observation
    achieved; ``desired[i]`` its original goal. Returns ``goal``, ``reward`` and
    ``relabelled`` (which rows got a hindsight goal), one per row.
    """
    rows = np.asarray(rows)
    start, end = episode_start[rows], episode_end[rows]
    if cfg.strategy == "future":
        source = rng.integers(rows, end)
    elif cfg.strategy == "final":
        source = end - 1
    else:
        source = rng.integers(start, end)
    relabelled = rng.random(len(rows)) < cfg.k / (cfg.k + 1)
    goal = np.where(relabelled[:, None], next_achieved[source], desired[rows])
    reward = np.asarray(compute_reward(next_achieved[rows], goal, {}), dtype=np.float32)
    return {"goal": goal, "reward": reward, "relabelled": relabelled}


def episode_bounds(episode_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per transition, the first and one-past-last transition of its episode (transitions stored in order)."""
    episode_index = np.asarray(episode_index)
    change = np.flatnonzero(np.diff(episode_index)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(episode_index)]])
    run = np.repeat(np.arange(len(starts)), ends - starts)
    return starts[run], ends[run]
