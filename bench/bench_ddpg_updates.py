"""DDPG gradient updates per second on 64x64 RGB frames, batch 128, two threads: what freezing the encoder buys.

Rows, all on the same frames (random-action QuadRoom flights, with the detector's real achieved goals):

* ours: ``train.ddpg.DDPG`` on ``EpisodeBuffer`` samples (HER ``future``, k=4, ``success_ends_episode``)
  of features from a frozen ``train.goal_policy.FrameEncoder``: an MLP step on [64 features + 6 state]
  + 4-d goal, with Q-filtered behaviour cloning (``bc_weight=1``, half the episodes marked as
  demonstrations; the filter's extra critic pass makes this the costlier form of the MGH stage's update,
  whose default clones without it). Also ``buffer.sample`` alone, the one-off cost of encoding frames
  (``FrameEncoder.encode``, batched as for the dataset and imagined rollouts, and one frame at a time
  as ``fly_episode`` does), and the amortised rate at the MGH loop's ratio of 40 updates per episode
  of ~85 new frames (and, for the ``mgh`` variant, plus the 32 x 3 imagined transitions, 192 frames,
  it encodes per episode; the world model's own cost is not counted).
* end to end: the same FrameEncoder inside the critic, trained by the critic loss on raw frames every
  update (target encoder for the next frames); the actor reads detached features.
* Stable-Baselines3 DDPG, ``CnnPolicy`` on a 64x64x3 uint8 Box observation, and ``MultiInputPolicy``
  with ``HerReplayBuffer`` (``future``, 4) on a Dict observation (image, state, achieved and desired
  goal); SB3 defaults otherwise (NatureCNN, net_arch [400, 300], separate actor and critic CNNs).
  The replay buffer is filled by ``learn()`` with random actions (``learning_starts``), then
  ``model.train(gradient_steps, batch_size=128)`` is timed directly. The rows are skipped, with a
  note, where SB3 is not installed (``pip install -e '.[bench]'``, i.e. stable-baselines3==2.9.2,
  which installs with no change to the pinned packages; ``pip install --no-deps
  stable-baselines3==2.9.2`` also works).

Each rate is measured for a time budget after a warm-up; ``cpu_ms_each`` is the process CPU time per
item (both threads), a rough guide where the machine is shared. The encoder weights are untrained:
speed does not depend on them. On a machine shared with other CPU-bound jobs two torch threads can be
several times slower than one (each parallel region waits for a descheduled thread): compare with
``--threads 1`` there.

Usage: python bench/bench_ddpg_updates.py [--quick] [--threads 2]
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from _common import report
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.target import DESIRED_GOAL, sparse_reward
from train.ddpg import DDPG, DDPGConfig, EpisodeBuffer
from train.goal_policy import ACTION_DIM, GOAL_DIM, FrameEncoder
from train.her import HerConfig
from train.mgh import reward
from train.nets import mlp
from train.world_model import Normaliser, images_to_tensor

BATCH = 128
UPDATES_PER_EPISODE, FRAMES_PER_EPISODE, IMAGINED_FRAMES = 40, 85, 2 * 32 * 3
HER = HerConfig("future", 4)
CFG = DDPGConfig(batch_size=BATCH, bc_weight=1.0)
"""DDPG defaults as in ``MghConfig`` (which sets bc_weight=1), at batch 128."""


def flights(transitions: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """Random-action QuadRoom episodes (85 steps at most; action scale 0.5, so some end in a collision)."""
    env, rng, out, total = QuadRoomEnv(max_steps=FRAMES_PER_EPISODE), np.random.default_rng(seed), [], 0
    while total < transitions:
        obs, _ = env.reset(seed=seed + len(out))
        ep = {"image": [obs["observation"]["image"]], "state": [obs["observation"]["state"]],
              "achieved": [obs["achieved_goal"]], "action": []}
        done, info = False, {}
        while not done:
            action = (0.5 * rng.uniform(-1, 1, ACTION_DIM)).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            for key, value in (("image", obs["observation"]["image"]), ("state", obs["observation"]["state"]),
                               ("achieved", obs["achieved_goal"]), ("action", action)):
                ep[key].append(value)
        ep = {k: np.stack(v) for k, v in ep.items()}
        ep["crashed"] = bool(info.get("collision", False))
        out.append(ep)
        total += len(ep["action"])
    return out


def measure(step: Callable[[], int], budget_s: float, warmup: int = 1, min_items: int = 1) -> tuple[float, float]:
    """Items per wall second and CPU milliseconds per item; ``step`` does some work and returns its item count."""
    for _ in range(warmup):
        step()
    n, wall, cpu = 0, time.perf_counter(), time.process_time()
    while n < min_items or time.perf_counter() - wall < budget_s:
        n += step()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return n / wall, 1000 * cpu / n


def row(what: str, rate: float, cpu_ms: float, unit: str = "updates") -> dict:
    return {"what": what, "per_s": rate, "unit": unit, "ms_each": 1000 / rate, "cpu_ms_each": cpu_ms,
            "rel_ours": float("nan")}


def fill(buffer: EpisodeBuffer, episodes: list[dict], obs: list[np.ndarray]) -> EpisodeBuffer:
    for i, (ep, x) in enumerate(zip(episodes, obs)):
        terminal = np.zeros(len(ep["action"]), np.float32)
        terminal[-1] = float(ep["crashed"])
        buffer.add_episode(x, ep["achieved"], DESIRED_GOAL, ep["action"], terminal=terminal, demo=i % 2 == 0)
    return buffer


def ours(episodes: list[dict], normaliser: Normaliser, budget_s: float) -> list[dict]:
    torch.manual_seed(0)
    encoder = FrameEncoder().eval()
    frames = np.concatenate([ep["image"] for ep in episodes])
    batched, batched_cpu = measure(lambda: len(encoder.encode(frames)), budget_s / 2)
    single_frames = frames[:200]

    def one_at_a_time() -> int:
        for frame in single_frames:
            encoder.encode(frame[None])
        return len(single_frames)

    single, single_cpu = measure(one_at_a_time, budget_s / 2)
    obs = [np.concatenate([encoder.encode(ep["image"]), normaliser.encode(ep["state"])], -1) for ep in episodes]
    buffer = fill(EpisodeBuffer(success_ends_episode=True), episodes, obs)
    agent, rng = DDPG(obs[0].shape[1], GOAL_DIM, ACTION_DIM, CFG, seed=0), np.random.default_rng(0)

    def update() -> int:
        agent.update(buffer.sample(BATCH, rng, HER, reward))
        return 1

    def sample() -> int:
        for _ in range(20):
            buffer.sample(BATCH, rng, HER, reward)
        return 20

    rate, cpu = measure(update, budget_s, warmup=20)
    sample_rate, sample_cpu = measure(sample, budget_s / 4)

    def amortised(updates: int, frames_single: int, frames_batched: int) -> tuple[float, float]:
        seconds = updates / rate + frames_single / single + frames_batched / batched
        cpu_ms = updates * cpu + frames_single * single_cpu + frames_batched * batched_cpu
        return updates / seconds, cpu_ms / updates

    u, f = UPDATES_PER_EPISODE, FRAMES_PER_EPISODE
    return [row(f"ours: DDPG MLP update on frozen features, HER future/4 ({len(buffer)} transitions)", rate, cpu),
            row("ours: buffer.sample only (HER relabel + gather)", sample_rate, sample_cpu, "samples"),
            row(f"ours: FrameEncoder.encode, batches of 512 ({len(frames)} frames)", batched, batched_cpu, "frames"),
            row("ours: FrameEncoder.encode, one frame at a time (fly_episode)", single, single_cpu, "frames"),
            row(f"ours amortised: {u} updates per {f} new frames (batched encode)", *amortised(u, 0, f)),
            row(f"ours amortised: {u} updates per {f} new frames (one at a time)", *amortised(u, f, 0)),
            row(f"ours amortised, mgh: {u} updates per {f} real + {IMAGINED_FRAMES} imagined frames",
                *amortised(u, f, IMAGINED_FRAMES))]


class EndToEnd:
    """DDPG whose critic is FrameEncoder + MLP, trained on raw frames each update; actor on detached features."""

    def __init__(self, frames: np.ndarray, state_dim: int, cfg: DDPGConfig, seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.frames, self.cfg = frames, cfg
        self.encoder = FrameEncoder()
        width = self.encoder.n_features + state_dim + GOAL_DIM
        self.critic, self.actor = mlp(width + ACTION_DIM, 1, cfg.hidden), mlp(width, ACTION_DIM, cfg.hidden)
        self.encoder_target, self.critic_target = copy.deepcopy(self.encoder), copy.deepcopy(self.critic)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_opt = torch.optim.Adam([*self.encoder.parameters(), *self.critic.parameters()], cfg.critic_lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), cfg.actor_lr)

    def update(self, batch: dict[str, np.ndarray]) -> None:
        """``batch['obs']`` rows are [frame index, normalised state]; the frames are looked up and encoded here."""
        t = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in batch.items()}
        images = images_to_tensor(self.frames[batch["obs"][:, 0].astype(np.int64)])
        next_images = images_to_tensor(self.frames[batch["next_obs"][:, 0].astype(np.int64)])
        goal, action = t["goal"], t["action"]
        with torch.no_grad():
            nx = torch.cat([self.encoder_target(next_images), t["next_obs"][:, 1:], goal], -1)
            next_q = self.critic_target(torch.cat([nx, torch.tanh(self.actor_target(nx))], -1)).squeeze(-1)
            y = t["reward"] + self.cfg.gamma * (1 - t["done"]) * next_q
        x = torch.cat([self.encoder(images), t["obs"][:, 1:], goal], -1)
        critic_loss = F.mse_loss(self.critic(torch.cat([x, action], -1)).squeeze(-1), y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        x = x.detach()
        pre = torch.tanh(self.actor(x))
        q_pi = self.critic(torch.cat([x, pre], -1)).squeeze(-1)
        actor_loss = -q_pi.mean() + self.cfg.action_l2 * pre.pow(2).mean()
        if self.cfg.bc_weight:
            with torch.no_grad():
                better = t["demo"] * (self.critic(torch.cat([x, action], -1)).squeeze(-1) > q_pi).float()
            bc = (better * (pre - action).pow(2).sum(-1)).sum() / better.sum().clamp(min=1.0)
            actor_loss = actor_loss + self.cfg.bc_weight * bc
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            for net, target in ((self.encoder, self.encoder_target), (self.critic, self.critic_target),
                                (self.actor, self.actor_target)):
                for p, tp in zip(net.parameters(), target.parameters()):
                    tp.mul_(1 - self.cfg.tau).add_(self.cfg.tau * p)


def end_to_end(episodes: list[dict], normaliser: Normaliser, budget_s: float) -> dict:
    frames = np.concatenate([ep["image"] for ep in episodes])
    offsets = np.cumsum([0] + [len(ep["image"]) for ep in episodes])
    obs = [np.concatenate([np.arange(o, o + len(ep["image"]), dtype=np.float32)[:, None],
                           normaliser.encode(ep["state"])], -1) for o, ep in zip(offsets, episodes)]
    buffer = fill(EpisodeBuffer(success_ends_episode=True), episodes, obs)
    agent, rng = EndToEnd(frames, obs[0].shape[1] - 1, CFG), np.random.default_rng(0)

    def update() -> int:
        agent.update(buffer.sample(BATCH, rng, HER, reward))
        return 1

    return row("end to end: FrameEncoder in the critic, trained on raw frames each update",
               *measure(update, budget_s, warmup=3, min_items=3))


def sb3_rows(episodes: list[dict], budget_s: float) -> list[dict]:
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3 import HerReplayBuffer

    class Replay(gym.Env):
        """Serves the recorded flights' frames (whatever the action), so SB3 sees the same images."""

        def __init__(self, goal_dict: bool) -> None:
            image = spaces.Box(0, 255, (64, 64, 3), np.uint8)
            self.observation_space = spaces.Dict({
                "observation": image, "state": spaces.Box(-np.inf, np.inf, (6,), np.float32),
                "achieved_goal": spaces.Box(0.0, 1.0, (GOAL_DIM,), np.float32),
                "desired_goal": spaces.Box(0.0, 1.0, (GOAL_DIM,), np.float32)}) if goal_dict else image
            self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
            self.goal_dict, self.episode, self.t = goal_dict, -1, 0

        def _obs(self):
            ep = episodes[self.episode]
            if not self.goal_dict:
                return ep["image"][self.t]
            return {"observation": ep["image"][self.t], "state": ep["state"][self.t].astype(np.float32),
                    "achieved_goal": ep["achieved"][self.t].astype(np.float32), "desired_goal": DESIRED_GOAL.copy()}

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            self.episode, self.t = (self.episode + 1) % len(episodes), 0
            return self._obs(), {}

        def step(self, action):
            ep = episodes[self.episode]
            self.t += 1
            r = float(sparse_reward(ep["achieved"][self.t], DESIRED_GOAL))
            end = self.t == len(ep["action"])
            terminated = bool(r > 0 or (end and ep["crashed"]))
            return self._obs(), r, terminated, end and not terminated, {"is_success": r > 0}

        def compute_reward(self, achieved_goal, desired_goal, info):
            return sparse_reward(achieved_goal, desired_goal)

    transitions = sum(len(ep["action"]) for ep in episodes)
    rows = []
    for policy, goal_dict, label in (("CnnPolicy", False, "SB3 DDPG CnnPolicy, image Box obs"),
                                     ("MultiInputPolicy", True, "SB3 DDPG MultiInputPolicy + HerReplayBuffer "
                                                                "future/4, Dict obs")):
        her = {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
        kwargs = {"replay_buffer_class": HerReplayBuffer, "replay_buffer_kwargs": her} if goal_dict else {}
        model = SB3DDPG(policy, Replay(goal_dict), buffer_size=transitions + 100, learning_starts=transitions,
                        batch_size=BATCH, seed=0, device="cpu", **kwargs)
        model.learn(transitions)  # random actions only: no training before learning_starts

        def train(model=model) -> int:
            model.train(gradient_steps=2, batch_size=BATCH)
            return 2

        rows.append(row(f"{label} ({model.replay_buffer.size()} transitions)",
                        *measure(train, budget_s, warmup=1, min_items=4)))
        del model
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="about a minute: fewer frames, shorter budgets")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (the MGH stage's default is 2)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    transitions, budget = (1000, 5.0) if args.quick else (4000, 25.0)
    load_before, started = os.getloadavg(), time.perf_counter()
    episodes = flights(transitions)
    normaliser = Normaliser.fit(np.concatenate([ep["state"] for ep in episodes]))
    rows = ours(episodes, normaliser, budget / 2)
    rows.append(end_to_end(episodes, normaliser, budget))
    notes = {"batch": BATCH, "threads": torch.get_num_threads(), "her": "future, k=4", "bc_weight": CFG.bc_weight,
             "episodes": len(episodes), "transitions": sum(len(ep["action"]) for ep in episodes),
             "budget_s_per_row": budget, "quick": args.quick}
    try:
        import stable_baselines3
    except ImportError:
        print("note: stable-baselines3 is not importable; SB3 rows skipped "
              "(pip install -e '.[bench]', or pip install --no-deps stable-baselines3==2.9.2)")
        notes["sb3"] = "not installed: rows skipped"
    else:
        notes["sb3"] = stable_baselines3.__version__
        rows += sb3_rows(episodes, budget * 1.5)
    base = rows[0]["per_s"]
    for r in rows:
        if r["unit"] == "updates":
            r["rel_ours"] = r["per_s"] / base
    notes.update(load_average_before=list(load_before), load_average_after=list(os.getloadavg()),
                 wall_s=round(time.perf_counter() - started, 1),
                 rel_ours="updates/s relative to the first row (ours, updates only)")
    report("ddpg_updates", rows, notes)


if __name__ == "__main__":
    main()
