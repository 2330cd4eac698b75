"""DDPG + HER on a tiny state-only goal task: it must reach goals far more often than a random policy."""

from __future__ import annotations

import io

import numpy as np
import torch

from train.ddpg import DDPG, DDPGConfig, EpisodeBuffer
from train.her import HerConfig

STEPS, SPEED, TOLERANCE = 20, 0.1, 0.1


def reward(achieved: np.ndarray, desired: np.ndarray, info: dict) -> np.ndarray:
    """Sparse: 1 within TOLERANCE of the goal (batched, like QuadRoom's compute_reward)."""
    return (np.linalg.norm(achieved - desired, axis=-1) < TOLERANCE).astype(np.float32)


def fly(rng: np.random.Generator, act) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A point in [-1, 1]^2 moved by velocity commands toward a random goal; returns the episode."""
    position, goal = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    positions, actions = [position.copy()], []
    for _ in range(STEPS):
        a = np.asarray(act(position, goal), dtype=np.float32)
        position = np.clip(position + SPEED * a, -1, 1)
        positions.append(position.copy())
        actions.append(a)
    positions = np.array(positions, dtype=np.float32)
    return positions, positions, goal.astype(np.float32), np.array(actions)


def success_rate(act, episodes: int = 100, seed: int = 123) -> float:
    """Share of episodes that end within TOLERANCE of their goal."""
    rng = np.random.default_rng(seed)
    hits = []
    for _ in range(episodes):
        _, achieved, goal, _ = fly(rng, act)
        hits.append(reward(achieved[-1], goal, {}))
    return float(np.mean(hits))


def train(her: HerConfig | None, episodes: int = 150, seed: int = 0) -> DDPG:
    rng = np.random.default_rng(seed)
    agent = DDPG(2, 2, 2, DDPGConfig(hidden=(64, 64), batch_size=128), seed=seed)
    buffer = EpisodeBuffer()
    for _ in range(episodes):
        buffer.add_episode(*fly(rng, lambda s, g: agent.act(s, g, rng)))
        for _ in range(10):
            agent.update(buffer.sample(128, rng, her, reward))
    return agent


def test_buffer_stores_transitions_of_whole_episodes():
    rng = np.random.default_rng(0)
    buffer = EpisodeBuffer()
    for _ in range(3):
        buffer.add_episode(*fly(rng, lambda s, g: np.zeros(2)))
    assert len(buffer) == 3 * STEPS and buffer.episodes == 3
    batch = buffer.sample(64, rng, None, reward)
    assert batch["obs"].shape == (64, 2) and batch["goal"].shape == (64, 2)
    np.testing.assert_array_equal(batch["obs"], batch["next_obs"])  # a zero command does not move the point


def test_ddpg_her_reaches_goals_far_more_often_than_random_and_than_ddpg_alone():
    rng = np.random.default_rng(5)
    random_rate = success_rate(lambda s, g: rng.uniform(-1, 1, 2))
    with_her = train(HerConfig("future", k=4))
    plain = train(None)
    learned = success_rate(lambda s, g: with_her.act(s, g))
    assert learned >= 0.8 and learned > random_rate + 0.6, (learned, random_rate)
    # Sparse reward, 150 episodes: without hindsight goals DDPG barely ever sees a reward.
    assert learned > success_rate(lambda s, g: plain.act(s, g)) + 0.5


def test_q_filter_clones_only_demonstrations_the_critic_rates_better() -> None:
    """The critic learns that the demonstrated action scores 0 and another scores 1: the Q-filtered actor
    follows the critic, the unfiltered one (``q_filter=False``, the MGH loop's default) clones the demonstration."""
    rng = np.random.default_rng(0)
    demo_action, good_action = np.array([0.6, -0.6]), np.array([-0.6, 0.6])
    n = 256
    obs, goal = rng.uniform(-1, 1, (n, 2)), rng.uniform(-1, 1, (n, 2))
    demo = (np.arange(n) % 2).astype(np.float32)
    batch = {"obs": obs, "goal": goal, "next_obs": obs, "done": np.ones(n),
             "action": np.where(demo[:, None] > 0, demo_action, good_action), "reward": 1.0 - demo, "demo": demo}
    final = {}
    for q_filter in (True, False):
        agent = DDPG(2, 2, 2, DDPGConfig(hidden=(64, 64), action_l2=0.0, bc_weight=5.0), seed=0)
        for _ in range(400):
            agent.update(batch, q_filter=q_filter)
        final[q_filter] = agent.act(obs, goal).mean(0)
    for q_filter, towards, away in ((True, good_action, demo_action), (False, demo_action, good_action)):
        assert np.linalg.norm(final[q_filter] - towards) < np.linalg.norm(final[q_filter] - away), (q_filter, final)


def test_actor_average_is_the_running_mean_then_an_exponential_average_of_the_actor() -> None:
    """``policy_average`` r: after update n the average moved toward the actor by max(r, 1/n); 0 is the actor."""
    rng = np.random.default_rng(0)
    n = 64
    batch = {k: rng.uniform(-1, 1, (n, 2)) for k in ("obs", "goal", "next_obs", "action")}
    batch.update(reward=rng.random(n), done=np.zeros(n))
    plain = DDPG(2, 2, 2, DDPGConfig(hidden=(8,)))
    assert plain.actor_average is plain.actor
    agent = DDPG(2, 2, 2, DDPGConfig(hidden=(8,), policy_average=0.3, actor_lr=0.05), seed=0)
    expected = [p.detach().clone() for p in agent.actor.parameters()]
    for step in range(1, 7):
        agent.update(batch)
        rate = max(0.3, 1 / step)
        expected = [e + rate * (p.detach() - e) for e, p in zip(expected, agent.actor.parameters())]
    for e, a, p in zip(expected, agent.actor_average.parameters(), agent.actor.parameters()):
        assert np.allclose(e.numpy(), a.detach().numpy(), atol=1e-6)
        assert not np.allclose(a.detach().numpy(), p.detach().numpy())  # it lags the actor


def _round_trip(state: dict) -> dict:
    """Through torch.save and a ``weights_only`` load, as a trainer checkpoint goes."""
    file = io.BytesIO()
    torch.save(state, file)
    file.seek(0)
    return torch.load(file, weights_only=True)


def test_agent_and_buffer_resume_exactly_from_their_state_dicts() -> None:
    rng = np.random.default_rng(0)
    buffer = EpisodeBuffer()
    for _ in range(4):
        buffer.add_episode(*fly(rng, lambda s, g: rng.uniform(-1, 1, 2)))
    cfg = DDPGConfig(hidden=(16,), policy_average=0.1)
    agent = DDPG(2, 2, 2, cfg, seed=0)
    her = HerConfig("future", k=4)
    for _ in range(3):
        agent.update(buffer.sample(32, rng, her, reward))
    copy, copied = DDPG(2, 2, 2, cfg, seed=1), EpisodeBuffer()
    copy.load_state_dict(_round_trip(agent.state_dict()))
    copied.load_state_dict(_round_trip(buffer.state_dict()))
    assert (len(copied), copied.episodes, copied.relabelled) == (len(buffer), buffer.episodes, buffer.relabelled)
    losses = [a.update(b.sample(32, np.random.default_rng(7), her, reward)) for a, b in ((agent, buffer),
                                                                                         (copy, copied))]
    assert losses[0] == losses[1]
    for net in ("actor", "critic", "actor_target", "critic_target", "actor_average"):
        for p, q in zip(getattr(agent, net).parameters(), getattr(copy, net).parameters()):
            assert torch.equal(p, q), net
