"""Rollout collection for PPO: in this process, or as Ray actors (``--workers N``).

A :class:`Collector` owns a :class:`~train.ppo_envs.BatchEnv` and a copy of the policy; given
the learner's weights it plays T steps in every env of its batch and returns a
:class:`Rollout` — observations, masks, actions, their log-probabilities and values under those
weights, rewards and ends — plus the episodes that finished. With Ray each collector is an
actor with its own envs and seed; the learner concatenates their rollouts along the env axis,
so N workers of B/N envs give batches of the same shape and distribution as one worker of B.
Values at horizon cuts are folded into the reward (``r + γ V(s_T)``) here, where the state is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import torch

from mghdata.errors import MghdataError
from mghdata.parallel import start_ray
from train.ppo_envs import BatchEnv
from train.tactical_policy import PolicySpec, TacticalActorCritic, as_tensor


@dataclass
class Rollout:
    """T steps of B envs with A agents: arrays (T, B, A, ...) unless said."""

    obs: np.ndarray
    mask: np.ndarray
    """(T, B, A, M) int8 (M = 0 without tactical heads)."""
    critic: np.ndarray
    raw_manoeuvre: np.ndarray
    """The Gaussian sample before clipping to [-1, 1] (what the log-probability is of)."""
    tactical: np.ndarray
    logp: np.ndarray
    """(T, B, A, heads)."""
    values: np.ndarray
    """(T, B, A, K)."""
    rewards: np.ndarray
    """(T, B, A, K), horizon cuts already bootstrapped."""
    dones: np.ndarray
    """(T, B): the episode ended after this step (either way)."""
    last_values: np.ndarray
    """(B, A, K): values of the states after the last step."""

    @property
    def steps(self) -> int:
        """Agent-steps in the rollout."""
        T, B, A = self.obs.shape[:3]
        return T * B * A

    @staticmethod
    def concat(parts: list[Rollout]) -> Rollout:
        """Rollouts of several collectors as one, along the env axis."""
        out = {}
        for f in fields(Rollout):
            axis = 0 if f.name == "last_values" else 1
            out[f.name] = np.concatenate([getattr(p, f.name) for p in parts], axis)
        return Rollout(**out)


class Collector:
    """Plays a policy in its own batch of envs (one per process when run by Ray)."""

    def __init__(self, make_env: Callable[[], BatchEnv], spec: PolicySpec, seed: int, gamma: float,
                 threads: int | None = None) -> None:
        if threads:
            torch.set_num_threads(threads)
        self.env = make_env()
        self.model = TacticalActorCritic(spec).eval()
        self.gamma = gamma
        self.generator = torch.Generator().manual_seed(seed)
        self.current = self.env.reset(seed=seed)

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        self.model.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})

    @torch.no_grad()
    def act(self, obs: np.ndarray, mask: np.ndarray | None, deterministic: bool = False
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw manoeuvre (B, A, d), tactical ids (B, A, H) and log-probabilities (B, A, heads)."""
        B, A = obs.shape[:2]
        heads = self.model.heads(as_tensor(obs), None if mask is None else torch.as_tensor(mask))
        raw, tactical = heads.mode() if deterministic else heads.sample(self.generator)
        logp = heads.log_prob(raw, tactical)
        return (raw.numpy().reshape(B, A, -1), tactical.numpy().reshape(B, A, -1), logp.numpy().reshape(B, A, -1))

    @torch.no_grad()
    def collect(self, weights: dict[str, np.ndarray] | None, steps: int) -> tuple[Rollout, list[dict]]:
        if weights is not None:
            self.set_weights(weights)
        keys = ("obs", "mask", "critic", "raw_manoeuvre", "tactical", "logp", "values", "rewards", "dones")
        buf: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        episodes: list[dict] = []
        for _ in range(steps):
            cur = self.current
            raw, tactical, logp = self.act(cur.obs, cur.mask)
            values = self.model.values(as_tensor(cur.critic)).numpy()
            step = self.env.step(np.clip(raw, -1.0, 1.0), tactical)
            rewards = step.rewards.copy()
            cut = step.truncated & ~step.terminated
            if cut.any():
                rewards[cut] += self.gamma * self.model.values(as_tensor(step.final_critic[cut])).numpy()
            mask = cur.mask if cur.mask is not None else np.zeros((*cur.obs.shape[:2], 0), np.int8)
            for k, v in zip(keys, (cur.obs, mask, cur.critic, raw, tactical, logp, values, rewards,
                                   step.terminated | step.truncated)):
                buf[k].append(v)
            episodes += step.episodes
            self.current = step.next
        last = self.model.values(as_tensor(self.current.critic)).numpy()
        return Rollout(**{k: np.stack(v) for k, v in buf.items()}, last_values=last), episodes


class Collectors:
    """``workers`` collectors, here (one) or as Ray actors; ``collect`` returns their joint rollout."""

    def __init__(self, make_env: Callable[[int], BatchEnv], num_envs: int, workers: int, spec: PolicySpec,
                 seed: int, gamma: float, ray_address: str | None = None) -> None:
        if num_envs % workers:
            raise MghdataError(f"--num-envs {num_envs} must be a multiple of --workers {workers}")
        per = num_envs // workers
        self.ray = None
        if workers == 1 and ray_address is None:
            self.local = Collector(lambda: make_env(per), spec, seed, gamma)
            return
        import ray

        self.owns_ray = start_ray(ray_address)
        self.ray = ray
        # Locally every actor is placed (2 cores may host 4 collectors); on a cluster one core each spreads them.
        remote = ray.remote(Collector).options(num_cpus=1 if ray_address else 0)
        self.actors = [remote.remote(_EnvFactory(make_env, per), spec, seed + 1000 * i, gamma, 1)
                       for i in range(workers)]

    def collect(self, weights: dict[str, np.ndarray], steps: int) -> tuple[Rollout, list[dict]]:
        if self.ray is None:
            return self.local.collect(weights, steps)
        ref = self.ray.put(weights)
        results = self.ray.get([a.collect.remote(ref, steps) for a in self.actors])
        return Rollout.concat([r for r, _ in results]), [e for _, eps in results for e in eps]

    def close(self) -> None:
        if self.ray is not None:
            for a in self.actors:
                self.ray.kill(a)
            if self.owns_ray:
                self.ray.shutdown()
            self.ray = None


@dataclass
class _EnvFactory:
    """``make_env(n)`` bound to a size, as a picklable zero-argument callable for a Ray actor."""

    make_env: Callable[[int], BatchEnv]
    num_envs: int

    def __call__(self) -> BatchEnv:
        return self.make_env(self.num_envs)
