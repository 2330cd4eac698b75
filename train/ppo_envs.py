"""The batched multi-agent envs PPO trains on, behind one small interface.

A :class:`BatchEnv` steps B copies of a task with A agents each and auto-resets: arrays are
(B, A, ...). Rewards come in K channels, one per critic: the hybrid PPO has one (the env's
reward); the four-worker PPO four, one per worker (:data:`FOUR_WORKER_REWARDS`). Where an
episode is cut by the horizon, the env hands back the critic input of its last state so the
learner can bootstrap its value instead of treating the cut as an end.

Two kinds: :class:`TacticalBatchEnv` (the tactical simulator's scenarios) and
:class:`GymBatchEnv` (any gymnasium env with a Box action space, e.g. ``Pendulum-v1``: the
sanity check of the continuous part).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import gymnasium as gym
import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.tactical.log import observation_feature_names
from mghdata.tactical.vec_env import DAMAGE_LEVELS, ENEMY_HIT_DESTROYED, TacticalVecEnv
from train.tactical_policy import ALGOS, PolicySpec

FOUR_WORKER_REWARDS = {
    "manoeuvre": "own hit + enemy hit (the env's reward: where it flies decides both)",
    "self-sensor": "own hit + enemy hit (radar finds targets, jammer and chaff defeat missiles)",
    "fire-sensor": "the enemy hit of its own shots only (the shooter's damage levels x 200/3)",
    "message": "enemy hit credited to the agent (with paper credit: the team's hits)",
}
"""The four workers' reward functions (§4.3: "each worker is rewarded based on their separate reward function")."""
CRITICS = ("local", "central")


@dataclass
class Obs:
    obs: np.ndarray
    """(B, A, D) float32: each agent's local observation."""
    mask: np.ndarray | None
    """(B, A, M) int8: the valid tactical actions, or None without tactical heads."""
    critic: np.ndarray
    """(B, A, C) float32: what the critic sees."""


@dataclass
class Step:
    next: Obs
    rewards: np.ndarray
    """(B, A, K) float32, one channel per critic."""
    terminated: np.ndarray
    """(B,) bool: ended by the rules (no value beyond)."""
    truncated: np.ndarray
    """(B,) bool: cut by the horizon."""
    final_critic: np.ndarray | None
    """(B, A, C): the critic input of the truncated episodes' last state (rows of the others unused)."""
    episodes: list[dict]
    """One dict per finished episode: ``return`` and, for tactical, ``enemy_hit``, ``own_hit``, ``outcome``."""


class BatchEnv(Protocol):
    num_envs: int

    def policy_spec(self, hidden: tuple[int, ...], std: float, learn_std: bool, shared: bool) -> PolicySpec: ...

    def reset(self, seed: int) -> Obs: ...

    def step(self, manoeuvre: np.ndarray, tactical: np.ndarray) -> Step: ...


class TacticalBatchEnv:
    """A tactical scenario for the ``hybrid`` (``single`` layout, 1 channel) or ``four-worker`` PPO (``groups``, 4)."""

    def __init__(self, scenario: str, num_envs: int, algo: str = "hybrid", critic: str = "local",
                 random_start: bool = False, max_steps: int | None = None, enemy_hit_credit: str = "paper") -> None:
        if algo not in ALGOS:
            raise BadArgumentError(f"--algo must be one of {', '.join(ALGOS)}, not {algo!r}")
        if critic not in CRITICS:
            raise BadArgumentError(f"--critic must be one of {', '.join(CRITICS)}, not {critic!r}")
        self.algo, self.critic_kind, self.num_envs = algo, critic, num_envs
        self.env = TacticalVecEnv(scenario, num_envs, layout="single" if algo == "hybrid" else "groups",
                                  random_start=random_start, max_steps=max_steps, enemy_hit_credit=enemy_hit_credit)
        self.n_agents = len(self.env.agents)
        n = self.n_agents
        self._onehot = np.broadcast_to(np.eye(n, dtype=np.float32), (num_envs, n, n))

    def policy_spec(self, hidden: tuple[int, ...], std: float, learn_std: bool, shared: bool) -> PolicySpec:
        layout, env = self.env.layout, self.env
        if self.algo == "hybrid":
            sizes, names = (layout.n_single,), (tuple(layout.action_names()),)
        else:
            from mghdata.tactical.log import mask_names

            flat = mask_names(layout)
            a, b, _ = layout.group_sizes
            sizes, names = layout.group_sizes, (tuple(flat[:a]), tuple(flat[a:a + b]), tuple(flat[a + b:]))
        critic = env.obs_size if self.critic_kind == "local" else env.state_size + self.n_agents
        return PolicySpec(obs_size=env.obs_size, critic_size=critic, action_dim=3, tactical_sizes=sizes,
                          n_critics=1 if self.algo == "hybrid" else 4, n_agents=self.n_agents, shared=shared,
                          hidden=hidden, std=std, learn_std=learn_std,
                          obs_names=tuple(observation_feature_names(env.sim.E)), tactical_names=names,
                          extra={"scenario": env.scenario.name, "algo": self.algo, "critic": self.critic_kind,
                                 "agents": env.agents})

    def _critic(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        if self.critic_kind == "local":
            return obs
        tiled = np.broadcast_to(state[:, None, :], (*obs.shape[:2], state.shape[-1]))
        return np.concatenate([tiled, self._onehot], -1).astype(np.float32)

    def reset(self, seed: int) -> Obs:
        obs, mask, _ = self.env.reset(seed=seed)
        return Obs(obs, mask, self._critic(obs, self.env.state()))

    def step(self, manoeuvre: np.ndarray, tactical: np.ndarray) -> Step:
        tactical = tactical[..., 0] if self.algo == "hybrid" else tactical
        obs, mask, reward, terminated, truncated, info = self.env.step(manoeuvre, tactical)
        if self.algo == "hybrid":
            rewards = reward[..., None]
        else:
            shooter = ENEMY_HIT_DESTROYED / DAMAGE_LEVELS * info["inflicted"]
            rewards = np.stack([reward, reward, shooter, info["enemy_hit"]], -1)
        episodes, final = [], None
        if "episode_done" in info:
            final = self._critic(info["final_observation"], info["final_state"])
            for b in np.nonzero(info["episode_done"])[0]:
                enemy, own = info["episode_enemy_hit"][b].sum(), info["episode_own_hit"][b].sum()
                episodes.append({"return": float(enemy + own), "enemy_hit": float(enemy), "own_hit": float(own),
                                 "length": int(info["episode_length"][b]), "outcome": str(info["outcome"][b])})
        return Step(Obs(obs, mask, self._critic(obs, self.env.state())), rewards.astype(np.float32),
                    terminated, truncated, final, episodes)


class GymBatchEnv:
    """B copies of a gymnasium env with a Box action space, as one agent each; actions in [-1, 1] are rescaled."""

    def __init__(self, env_id: str, num_envs: int) -> None:
        try:
            self.envs = [gym.make(env_id) for _ in range(num_envs)]
        except gym.error.Error as exc:
            raise BadArgumentError(f"--env {env_id!r}: {exc}") from None
        space = self.envs[0].action_space
        if not isinstance(space, gym.spaces.Box):
            raise BadArgumentError(f"--env {env_id!r} has a {type(space).__name__} action space; PPO here needs a Box")
        self.env_id, self.num_envs = env_id, num_envs
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.obs_size = int(np.prod(self.envs[0].observation_space.shape))
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, dtype=np.int64)

    def policy_spec(self, hidden: tuple[int, ...], std: float, learn_std: bool, shared: bool) -> PolicySpec:
        return PolicySpec(obs_size=self.obs_size, critic_size=self.obs_size, action_dim=len(self.low), hidden=hidden,
                          std=std, learn_std=learn_std, extra={"env": self.env_id})

    @staticmethod
    def _obs(rows: list[np.ndarray]) -> Obs:
        obs = np.stack(rows).astype(np.float32).reshape(len(rows), 1, -1)
        return Obs(obs, None, obs)

    def reset(self, seed: int) -> Obs:
        self._current = [env.reset(seed=seed + i)[0] for i, env in enumerate(self.envs)]
        return self._obs(self._current)

    def step(self, manoeuvre: np.ndarray, tactical: np.ndarray) -> Step:
        B = self.num_envs
        act = self.low + (np.clip(manoeuvre[:, 0], -1, 1) + 1) / 2 * (self.high - self.low)
        rewards, terminated, truncated = np.zeros(B), np.zeros(B, bool), np.zeros(B, bool)
        final, episodes = [], []
        for b, env in enumerate(self.envs):
            obs, rewards[b], terminated[b], truncated[b], _ = env.step(act[b])
            self._returns[b] += rewards[b]
            self._lengths[b] += 1
            final.append(obs)
            if terminated[b] or truncated[b]:
                episodes.append({"return": float(self._returns[b]), "length": int(self._lengths[b])})
                self._returns[b], self._lengths[b] = 0.0, 0
                obs, _ = env.reset()
            self._current[b] = obs
        return Step(self._obs(self._current), rewards.reshape(B, 1, 1).astype(np.float32), terminated, truncated,
                    self._obs(final).critic, episodes)

