"""Hybrid and four-worker PPO: learning on small known tasks, masks, checkpoints, Ray rollouts, transfer."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from mghdata.tactical.vec_env import TacticalVecEnv
from train.ppo import PPOConfig, gae, initial_model, make_batch_env, train
from train.ppo_envs import Obs, Step, TacticalBatchEnv
from train.rollouts import Collector, Rollout
from train.tactical_policy import (
    PolicySpec,
    TacticalActorCritic,
    TacticalPolicyPilot,
    as_tensor,
    load_policy,
    save_policy,
    transfer_state,
)


class ToyBatchEnv:
    """One-step bandit with a continuous and discrete part: aim at a target, pick the marked option.

    Observation: [target in [-1, 1], one-hot of the right option among ``n``]. The right option is
    always valid; a random half of the others are masked. Reward per head: ``-|a - target|`` for
    the manoeuvre and +1 for each tactical head that picks the right option; a random policy gets
    about -1 + heads x 1/(valid options). ``split`` gives each head its own reward channel (the
    four-worker case); otherwise one channel carries their sum (the hybrid case).
    """

    def __init__(self, num_envs: int, n: int = 4, heads: int = 1, split: bool = False) -> None:
        self.num_envs, self.n, self.heads, self.split = num_envs, n, heads, split
        self.rng = np.random.default_rng(0)
        self.violations = 0

    def policy_spec(self, hidden: tuple[int, ...], std: float, learn_std: bool, shared: bool) -> PolicySpec:
        return PolicySpec(obs_size=1 + self.n, critic_size=1 + self.n, action_dim=1,
                          tactical_sizes=(self.n,) * self.heads, n_critics=1 + self.heads if self.split else 1,
                          hidden=hidden, std=std, learn_std=learn_std)

    def _draw(self) -> Obs:
        B = self.num_envs
        self.target = self.rng.uniform(-1, 1, B)
        self.right = self.rng.integers(0, self.n, B)
        mask = self.rng.random((B, self.n)) < 0.5
        mask[np.arange(B), self.right] = True
        obs = np.concatenate([self.target[:, None], np.eye(self.n)[self.right]], 1).astype(np.float32)[:, None]
        self.mask = np.tile(mask, self.heads).astype(np.int8)[:, None]
        return Obs(obs, self.mask, obs)

    def reset(self, seed: int) -> Obs:
        self.rng = np.random.default_rng(seed)
        return self._draw()

    def step(self, manoeuvre: np.ndarray, tactical: np.ndarray) -> Step:
        B = self.num_envs
        picks = tactical[:, 0]                                             # (B, heads)
        valid = np.take_along_axis(self.mask[:, 0].reshape(B, self.heads, self.n), picks[..., None], -1)[..., 0]
        self.violations += int((valid == 0).sum())
        aim = -np.abs(manoeuvre[:, 0, 0] - self.target)
        hits = (picks == self.right[:, None]).astype(float)
        rewards = np.concatenate([aim[:, None], hits], 1) if self.split else (aim + hits.sum(1))[:, None]
        episodes = [{"return": float(aim[b] + hits[b].sum())} for b in range(B)]
        done = np.ones(B, bool)
        return Step(self._draw(), rewards[:, None].astype(np.float32), done, np.zeros(B, bool), None, episodes)


def toy_train(tmp_path: Path, heads: int, split: bool, steps: int = 12_000) -> tuple[float, float, ToyBatchEnv]:
    """Train PPO on the toy through the real loop's pieces; mean return of the first and last batches."""
    from train.ppo import make_optimiser, ppo_update

    cfg = PPOConfig(output=str(tmp_path / "toy"), scenario=None, env="toy", update_every=1000, epochs=10,
                    minibatches=4, std=0.5, learn_std=True, policy_lr=3e-3, value_lr=3e-3, reward_scale=1.0)
    env = ToyBatchEnv(100, heads=heads, split=split)
    collector = Collector(lambda: env, env.policy_spec((32,), 0.5, True, True), seed=0, gamma=0.99)
    torch.manual_seed(0)
    model = TacticalActorCritic(collector.model.spec)
    optimiser = make_optimiser(model, cfg)
    rng = np.random.default_rng(0)
    returns = []
    for _ in range(steps // 1000):
        weights = {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}
        rollout, episodes = collector.collect(weights, 10)
        returns.append(np.mean([e["return"] for e in episodes]))
        adv, ret = gae(rollout, cfg.gamma, cfg.gae_lambda)
        ppo_update(model, optimiser, rollout, adv, ret, cfg, rng)
    return returns[0], float(np.mean(returns[-2:])), env


@pytest.mark.parametrize("heads,split", [(1, False), (3, True)], ids=["hybrid", "four-worker"])
def test_ppo_learns_a_continuous_and_discrete_toy_and_never_breaks_a_mask(tmp_path: Path, heads: int,
                                                                           split: bool) -> None:
    first, last, env = toy_train(tmp_path, heads, split)
    best = float(heads)                                           # aim 0, every head right
    random = -0.6 + heads * 0.45                                  # E|a - target| ~ 0.6; 1 of ~2.5 valid options
    assert first < random + 0.25
    assert last > best - 0.45, (first, last)
    assert env.violations == 0


def test_gae_stops_at_episode_ends_and_bootstraps_the_rest() -> None:
    T, B, A, K = 3, 2, 1, 1
    z = np.zeros((T, B, A, 0))
    r = Rollout(obs=z, mask=z.astype(np.int8), critic=z, raw_manoeuvre=z, tactical=z.astype(np.int64),
                logp=np.zeros((T, B, A, 1)), values=np.zeros((T, B, A, K)), rewards=np.ones((T, B, A, K)),
                dones=np.array([[False, False], [True, False], [False, False]]), last_values=np.full((B, A, K), 10.0))
    adv, ret = gae(r, gamma=0.5, lam=1.0)
    assert ret[1, 0, 0, 0] == 1.0                                  # the episode ended: nothing after it counts
    assert ret[0, 0, 0, 0] == 1.5
    assert ret[2, 0, 0, 0] == 1.0 + 0.5 * 10                       # bootstrapped from the last value
    assert ret[0, 1, 0, 0] == pytest.approx(1 + 0.5 + 0.25 + 0.125 * 10)


def test_ppo_learns_pendulum_far_above_random(tmp_path: Path) -> None:
    cfg = PPOConfig(output=str(tmp_path / "pendulum"), scenario=None, env="Pendulum-v1", steps=30_000, num_envs=8,
                    update_every=1024, epochs=10, minibatches=4, policy_lr=1e-3, value_lr=3e-3, std=1.0,
                    learn_std=True, gamma=0.9, seed=0)
    run = train(cfg, progress=False)
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    first = np.mean([r["return"] for r in rows[:16]])
    last = np.mean([r["return"] for r in rows[-16:]])
    assert first < -1000                                           # random flailing: about -1200
    assert last > -700, (first, last)


def _policy_on_every_state(model: TacticalActorCritic, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        heads = model.heads(as_tensor(obs), torch.as_tensor(mask))
        man, tac = heads.mode()
    return np.concatenate([man.numpy(), tac.numpy()], -1)


@pytest.mark.parametrize("algo", ["hybrid", "four-worker"])
def test_tactical_policy_respects_masks_and_layouts(algo: str) -> None:
    env = TacticalBatchEnv("a2a-3v3", 8, algo=algo)
    spec = env.policy_spec((32,), 0.3, False, True)
    collector = Collector(lambda: env, spec, seed=3, gamma=0.99)
    rollout, _ = collector.collect(None, 60)
    sizes = np.cumsum((0, *spec.tactical_sizes))
    chosen = np.stack([np.take_along_axis(rollout.mask[..., sizes[i]:sizes[i + 1]], rollout.tactical[..., i:i + 1], -1)
                       for i in range(len(spec.tactical_sizes))], -1)
    assert chosen.min() == 1                                       # every tactical action taken was valid
    assert rollout.values.shape[-1] == (1 if algo == "hybrid" else 4)
    assert rollout.rewards.shape[-1] == rollout.values.shape[-1]


def test_four_worker_fire_sensor_reward_is_the_shooters_own() -> None:
    env = TacticalBatchEnv("a2a-3v3", 64, algo="four-worker")
    env.reset(seed=1)
    seen = False
    for _ in range(250):
        man, groups = env.env.rule_actions()
        step = env.step(man, groups)
        fire, message = step.rewards[..., 2], step.rewards[..., 3]
        assert np.array_equal(step.rewards[..., 0], step.rewards[..., 1])
        assert (fire >= 0).all() and (fire <= message + 1e-4).all()
        seen |= bool(((fire > 0) & (fire < message)).any())       # a wingman credited for a friend's hit
        if seen:
            break
    assert seen


def test_ray_with_two_workers_gives_the_same_model_and_comparable_returns(tmp_path: Path) -> None:
    base = dict(scenario=None, env="Pendulum-v1", steps=4096, num_envs=4, update_every=2048, epochs=2, seed=0)
    one = train(PPOConfig(output=str(tmp_path / "one"), **base), progress=False)
    two = train(PPOConfig(output=str(tmp_path / "two"), workers=2, **base), progress=False)
    m1, _ = load_policy(one)
    m2, _ = load_policy(two)
    assert {k: v.shape for k, v in m1.state_dict().items()} == {k: v.shape for k, v in m2.state_dict().items()}
    s1, s2 = (json.loads((r / "summary.json").read_text()) for r in (one, two))
    assert s1["steps"] == s2["steps"] == 4096
    assert abs(s1["final_return"] - s2["final_return"]) < 0.35 * abs(s1["final_return"])


def test_checkpoint_and_resume_continue_the_same_run(tmp_path: Path) -> None:
    cfg = PPOConfig(output=str(tmp_path / "run"), scenario="a2g-3v2", steps=2000, num_envs=4, update_every=1000,
                    epochs=2, checkpoint_every=1, max_steps=40)
    run = train(cfg, progress=False)
    saved, _ = load_policy(run)
    assert sorted(p.name for p in (run / "checkpoints").glob("step-*.safetensors")) == [
        "step-000001000.safetensors", "step-000002000.safetensors"]
    from train.run import saved_config

    resumed = saved_config(PPOConfig, run, steps=3000)
    state = torch.load(run / "checkpoints" / "trainer.pt", weights_only=True)
    assert all(torch.equal(state["model"][k], v) for k, v in saved.state_dict().items())
    train(resumed, resume=True, progress=False)
    s = json.loads((run / "summary.json").read_text())
    assert s["steps"] == 3000 and s["updates"] == 3
    updates = [json.loads(x)["update"] for x in (run / "updates.jsonl").read_text().splitlines()]
    assert updates == [1, 2, 3]


def test_ctrl_c_saves_the_policy_and_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "stopped"

    def interrupt_once_training() -> None:
        while not (out / "updates.jsonl").exists() or not (out / "updates.jsonl").read_text():
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_once_training, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        train(PPOConfig(output=str(out), scenario="a2g-3v2", steps=500_000, num_envs=4, update_every=500, epochs=1),
              progress=False)
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and 0 < s["steps"] < 500_000
    load_policy(out)


def test_transfer_to_another_scenario_acts_as_the_source_on_what_they_share() -> None:
    src_env, dst_env = TacticalBatchEnv("a2g-3v2", 1), TacticalBatchEnv("a2a-3v3", 1)
    torch.manual_seed(0)
    source = TacticalActorCritic(src_env.policy_spec((32, 32), 0.3, False, True))
    target = TacticalActorCritic(dst_env.policy_spec((32, 32), 0.3, False, True))
    skipped = transfer_state(source, target)
    assert skipped == []                                           # local critics: mapped like the actors
    s_names, t_names = source.spec.obs_names, target.spec.obs_names
    rng = np.random.default_rng(0)
    t_obs = rng.normal(size=(5, 2, len(t_names))).astype(np.float32)
    col = {n: i for i, n in enumerate(t_names)}
    s_obs = t_obs[:, :1, [col[n] for n in s_names]]                 # the source's view of the same state
    with torch.no_grad():
        s_heads = source.heads(torch.as_tensor(s_obs), None)
        t_heads = target.heads(torch.as_tensor(t_obs[:, :1]), None)
    assert torch.allclose(s_heads.mean, t_heads.mean, atol=1e-5)
    s_actions, t_actions = source.spec.tactical_names[0], target.spec.tactical_names[0]
    shared = [a for a in t_actions if a in s_actions]
    assert "fire_ir@enemy0" in shared and len(shared) < len(t_actions)
    s_idx, t_idx = [s_actions.index(a) for a in shared], [t_actions.index(a) for a in shared]
    assert torch.allclose(s_heads.logits[0][:, s_idx], t_heads.logits[0][:, t_idx], atol=1e-5)


def test_a_policy_of_another_scenario_is_refused_as_a_pilot_with_a_clear_error(tmp_path: Path) -> None:
    from mghdata.errors import BadInputError

    src = TacticalBatchEnv("a2g-3v2", 1)
    path = save_policy(tmp_path / "p.safetensors", TacticalActorCritic(src.policy_spec((8,), 0.3, False, True)))
    env = TacticalVecEnv("a2a-3v3", 1, layout="groups")
    with pytest.raises(BadInputError, match="tactical heads"):
        TacticalPolicyPilot.load(path, env.layout)
    path.write_bytes(b"not safetensors")
    with pytest.raises(BadInputError, match="cannot load policy weights"):
        load_policy(path)


def test_initial_model_from_a_ppo_run_of_the_same_scenario_is_an_exact_copy(tmp_path: Path) -> None:
    cfg = PPOConfig(output=str(tmp_path / "a"), scenario="a2g-3v2", steps=500, num_envs=2, update_every=500,
                    epochs=1, max_steps=30)
    run = train(cfg, progress=False)
    source, _ = load_policy(run)
    model, facts = initial_model(PPOConfig(output=str(tmp_path / "b"), scenario="a2g-3v2", init=str(run)),
                                 make_batch_env(cfg, 1))
    assert not facts["init_transfer"]
    for k, v in source.state_dict().items():
        assert torch.equal(model.state_dict()[k], v)
