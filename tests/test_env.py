"""mghdata/QuadRoom-v0: gymnasium API, goal-env contract, determinism, the expert vs random gap."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mghdata  # noqa: F401  (registers the env)
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.pilots import ExpertPilot, RandomPilot
from mghdata.quadroom.target import TargetLabel
from mghdata.vehicles.base import Observation


def test_passes_gymnasium_env_checker() -> None:
    check_env(QuadRoomEnv(), skip_render_check=True)


def test_registered_and_makeable() -> None:
    env = gym.make("mghdata/QuadRoom-v0")
    obs, _ = env.reset(seed=0)
    assert obs["observation"]["image"].shape == (64, 64, 3)
    assert env.action_space.shape == (3,)
    assert gym.make("mghdata/QuadRoom-v0", yaw_control=True).action_space.shape == (4,)


def test_reset_with_seed_is_deterministic() -> None:
    def rollout(seed: int) -> list[np.ndarray]:
        env = QuadRoomEnv()
        env.reset(seed=seed)
        env.action_space.seed(seed)
        return [env.step(env.action_space.sample())[0]["observation"]["image"] for _ in range(5)]

    a, b, c = rollout(1), rollout(1), rollout(2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_step_reward_is_compute_reward_and_batches() -> None:
    env = QuadRoomEnv()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    achieved = np.column_stack([rng.random(64) > 0.3, rng.uniform(0.3, 0.7, (64, 2)), rng.uniform(0.6, 1, 64)])
    desired = np.tile(env.reset(seed=0)[0]["desired_goal"], (64, 1))
    batched = env.compute_reward(achieved.astype(np.float32), desired, None)
    single = [env.compute_reward(a, d, None) for a, d in zip(achieved.astype(np.float32), desired)]
    assert np.array_equal(batched, np.array(single))
    assert 0 < batched.sum() < 64  # the sample holds both outcomes, so equality means something
    obs, reward, *_ = env.step(env.action_space.sample())
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)


def _observation(obs: dict, goal: np.ndarray) -> Observation:
    """The env's dict observation as the pilots see one (the label is the achieved goal)."""
    return Observation(0, [], obs["observation"]["state"], label=TargetLabel.from_goal(goal))


def _success_rate(pilot, episodes: int, seed: int) -> float:
    env = QuadRoomEnv()
    successes = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        pilot.reset(seed + episode)
        for _ in range(env.max_steps):
            action = pilot.act(_observation(obs, obs["achieved_goal"]))[:3]
            obs, reward, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                successes += reward > 0
                break
    return successes / episodes


def test_expert_mostly_succeeds_and_random_almost_never() -> None:
    expert = _success_rate(ExpertPilot(), episodes=30, seed=100)
    random = _success_rate(RandomPilot(), episodes=30, seed=100)
    assert expert >= 0.6, expert
    assert expert < 1.0  # the expert is human-like: it sometimes fails
    assert random <= 0.05, random


@pytest.mark.parametrize("wind", [0.0, 0.5])
def test_wind_pushes_a_hovering_drone(wind: float) -> None:
    env = QuadRoomEnv(wind_speed=wind)
    env.reset(seed=3)
    start = env.sim.dynamics.position.copy()
    for _ in range(5):
        env.step(np.zeros(3, np.float32))
    drift = np.linalg.norm(env.sim.dynamics.position - start)
    assert (drift > 0.2) if wind else (drift < 1e-9)
