"""HER relabelling on known trajectories: where goals come from, how often, and their rewards."""

from __future__ import annotations

import numpy as np
import pytest

from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.target import DESIRED_GOAL
from train.her import HerConfig, episode_bounds, relabel


def equal_goal_reward(achieved: np.ndarray, desired: np.ndarray, info: dict) -> np.ndarray:
    return np.all(achieved == desired, axis=-1).astype(np.float32)


def two_episodes() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Episode 0 has transitions 0-3, episode 1 transitions 4-6; transition i achieves goal [i]."""
    episode_index = np.array([0, 0, 0, 0, 1, 1, 1])
    start, end = episode_bounds(episode_index)
    next_achieved = np.arange(7, dtype=np.float32)[:, None]
    desired = np.full((7, 1), -1.0, dtype=np.float32)
    return start, end, next_achieved, desired


def test_episode_bounds():
    start, end = episode_bounds(np.array([3, 3, 5, 5, 5, 9]))
    assert start.tolist() == [0, 0, 2, 2, 2, 5]
    assert end.tolist() == [2, 2, 5, 5, 5, 6]


@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_relabelled_goals_come_from_the_right_part_of_the_episode(strategy):
    start, end, achieved, desired = two_episodes()
    rng = np.random.default_rng(0)
    rows = np.tile(np.arange(7), 400)
    out = relabel(rows, start, end, achieved, desired, HerConfig(strategy, k=4), rng, equal_goal_reward)
    goal = out["goal"][:, 0]
    hindsight = out["relabelled"]
    assert np.all(goal[~hindsight] == -1)  # kept: the original goal
    source = goal[hindsight].astype(int)
    row = rows[hindsight]
    assert np.all((source >= start[row]) & (source < end[row]))  # never from another episode
    if strategy == "future":
        assert np.all(source >= row)
        assert set(source[row == 0]) == {0, 1, 2, 3}  # every future step is drawn
    elif strategy == "final":
        assert np.all(source == end[row] - 1)
    else:
        assert set(source[row == 3]) == {0, 1, 2, 3}  # the past too
    assert hindsight.mean() == pytest.approx(4 / 5, abs=0.03)
    # the reward is recomputed for the goal actually used
    np.testing.assert_array_equal(out["reward"], (goal == achieved[rows, 0]).astype(np.float32))


def test_k_zero_keeps_every_goal():
    start, end, achieved, desired = two_episodes()
    out = relabel(np.arange(7), start, end, achieved, desired, HerConfig("future", k=0), np.random.default_rng(0),
                  equal_goal_reward)
    assert not out["relabelled"].any() and np.all(out["goal"] == -1) and not out["reward"].any()


def test_final_goal_makes_the_last_step_of_a_failed_flight_a_success_under_the_env_reward():
    env = QuadRoomEnv()
    # A flight that ends with the target visible but off-centre: a failure for the real goal.
    next_achieved = np.array([[0, 0, 0, 0], [1, 0.2, 0.4, 0.3], [1, 0.3, 0.45, 0.5]], dtype=np.float32)
    desired = np.tile(DESIRED_GOAL, (3, 1))
    assert env.compute_reward(next_achieved, desired, {}).sum() == 0
    start, end = episode_bounds(np.zeros(3, dtype=int))
    out = relabel(np.arange(3), start, end, next_achieved, desired, HerConfig("final", k=10**6),
                  np.random.default_rng(1), env.compute_reward)
    assert out["relabelled"].all()
    assert out["reward"].tolist() == [0.0, 0.0, 1.0]


def test_bad_settings():
    with pytest.raises(ValueError, match="strategy"):
        HerConfig("random")
    with pytest.raises(ValueError, match="k"):
        HerConfig("future", k=-1)
