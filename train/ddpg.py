"""DDPG with an episode replay buffer and optional HER: the learning core of the MGH stage.

Goal-conditioned actor ``pi(s, g) -> a in [-1, 1]^n`` and critic ``Q(s, g, a)``,
target networks with soft updates (``tau``), Gaussian exploration noise and the
HER paper's L2 penalty on the actor's pre-noise actions. Observations here are
flat vectors; the image encoder of the QuadRoom stage plugs in front of both.
The buffer stores whole episodes so HER (``train.her``) can relabel goals from
the same trajectory, real or generated, and knows which transitions end an
episode (success, where the task stops there, and collisions).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from mghdata.schema import Discount, NonNegativeFloat, PositiveFloat, PositiveInt, Probability, check_config
from train.her import HerConfig, episode_bounds, relabel
from train.nets import mlp


@dataclass(frozen=True)
class DDPGConfig:
    gamma: Discount = 0.98
    tau: Discount = 0.05
    """Soft target update rate (HER paper: polyak 0.95)."""
    actor_lr: PositiveFloat = 1e-3
    critic_lr: PositiveFloat = 1e-3
    batch_size: PositiveInt = 256
    hidden: tuple[PositiveInt, ...] = (256, 256)
    exploration_noise: NonNegativeFloat = 0.2
    """Gaussian action noise (std, in action units) while collecting."""
    random_action_prob: Probability = 0.2
    """Chance of a uniformly random action while collecting (HER paper: 0.3)."""
    action_l2: NonNegativeFloat = 1.0
    """Penalty on the actor's squared actions (HER paper)."""
    bc_weight: NonNegativeFloat = 0.0
    """Behaviour-cloning term on demonstration rows (Nair et al. 2018; ``update``'s ``q_filter``); 0 is plain DDPG."""
    policy_average: Probability = 0.0
    """Rate of ``actor_average``, an exponential moving average of the actor's weights (a running mean until
    1/updates falls below it); 0 makes ``actor_average`` the actor itself."""

    def __post_init__(self) -> None:
        check_config(self)


class DDPG:
    """Actor, critic, their targets and optimisers, and one update from a batch."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int, cfg: DDPGConfig, seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.cfg, self.action_dim = cfg, action_dim
        self.actor = mlp(obs_dim + goal_dim, action_dim, cfg.hidden)
        self.critic = mlp(obs_dim + goal_dim + action_dim, 1, cfg.hidden)
        self.actor_target = mlp(obs_dim + goal_dim, action_dim, cfg.hidden)
        self.critic_target = mlp(obs_dim + goal_dim + action_dim, 1, cfg.hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_average = copy.deepcopy(self.actor) if cfg.policy_average else self.actor
        """The actor to evaluate and deploy: its average over recent updates smooths their churn."""
        self._averaged = 0
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)

    def policy(self, obs: torch.Tensor, goal: torch.Tensor, target: bool = False) -> torch.Tensor:
        net = self.actor_target if target else self.actor
        return torch.tanh(net(torch.cat([obs, goal], -1)))

    def q(self, obs: torch.Tensor, goal: torch.Tensor, action: torch.Tensor, target: bool = False) -> torch.Tensor:
        net = self.critic_target if target else self.critic
        return net(torch.cat([obs, goal, action], -1)).squeeze(-1)

    @torch.no_grad()
    def act(self, obs: np.ndarray, goal: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """The policy's action for one observation or a batch; with ``rng``, explored (Gaussian noise or,
        sometimes, a uniformly random action)."""
        single = np.ndim(obs) == 1
        a = self.policy(torch.as_tensor(np.atleast_2d(obs), dtype=torch.float32),
                        torch.as_tensor(np.atleast_2d(goal), dtype=torch.float32)).numpy()
        if rng is not None:
            noisy = np.clip(a + rng.normal(0, self.cfg.exploration_noise, a.shape), -1, 1)
            uniform = rng.uniform(-1, 1, a.shape)
            a = np.where(rng.random((len(a), 1)) < self.cfg.random_action_prob, uniform, noisy)
        a = a.astype(np.float32)
        return a[0] if single else a

    def update(self, batch: dict[str, np.ndarray], q_filter: bool = True) -> dict[str, float]:
        """One critic and one actor step on ``batch`` (obs, goal, action, reward, next_obs, done), then soft targets.

        ``q_filter=False`` clones every demonstrated action rather than only those the critic rates above the
        actor's (Nair et al.'s Q-filter; see ``MghConfig.q_filter`` for why the MGH loop clones them all)."""
        t = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in batch.items()}
        with torch.no_grad():
            next_q = self.q(t["next_obs"], t["goal"], self.policy(t["next_obs"], t["goal"], target=True), target=True)
            y = t["reward"] + self.cfg.gamma * (1 - t["done"]) * next_q
        critic_loss = F.mse_loss(self.q(t["obs"], t["goal"], t["action"]), y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        pre = self.policy(t["obs"], t["goal"])
        q_pi = self.q(t["obs"], t["goal"], pre)
        actor_loss = -q_pi.mean() + self.cfg.action_l2 * pre.pow(2).mean()
        if self.cfg.bc_weight and "demo" in t:
            # Clone a demonstrated action (with the Q-filter: only where the critic rates it above the actor's own).
            with torch.no_grad():
                better = t["demo"] * ((self.q(t["obs"], t["goal"], t["action"]) > q_pi).float() if q_filter else 1.0)
            bc = (better * (pre - t["action"]).pow(2).sum(-1)).sum() / better.sum().clamp(min=1.0)
            actor_loss = actor_loss + self.cfg.bc_weight * bc
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
                for p, tp in zip(net.parameters(), target.parameters()):
                    tp.mul_(1 - self.cfg.tau).add_(self.cfg.tau * p)
            if self.cfg.policy_average:
                self._averaged += 1
                rate = max(self.cfg.policy_average, 1 / self._averaged)
                for p, ap in zip(self.actor.parameters(), self.actor_average.parameters()):
                    ap.lerp_(p, rate)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}

    def state_dict(self) -> dict:
        """Networks, targets, optimisers and the averaged actor, as tensors and plain values (``--resume``)."""
        nets = {name: getattr(self, name).state_dict() for name in _NETS}
        state = {**nets, "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                 "averaged": self._averaged}
        if self.actor_average is not self.actor:
            state["actor_average"] = self.actor_average.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        """What :meth:`state_dict` returned, into an agent of the same shape and settings."""
        for name in _NETS:
            getattr(self, name).load_state_dict(state[name])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self._averaged = int(state["averaged"])
        if self.actor_average is not self.actor:
            self.actor_average.load_state_dict(state["actor_average"])


_NETS = ("actor", "critic", "actor_target", "critic_target")


class EpisodeBuffer:
    """Transitions stored episode by episode, sampled with or without HER relabelling.

    ``success_ends_episode``: a transition that reaches its (possibly relabelled)
    goal is terminal, as in tasks whose episode stops at success (QuadRoom);
    otherwise episodes only end by time. A transition marked ``terminal`` when
    added (a collision) is terminal whatever its goal.
    """

    def __init__(self, success_ends_episode: bool = False) -> None:
        self.success_ends_episode = success_ends_episode
        self._parts: dict[str, list[np.ndarray]] = {k: [] for k in
                                                    ("obs", "next_obs", "action", "next_achieved", "desired",
                                                     "episode", "terminal", "demo")}
        self._arrays: dict[str, np.ndarray] | None = None
        self.episodes = 0
        self.generated = 0
        """Transitions that came from a world model rather than the real system."""
        self.relabelled = 0
        """Sampled transitions that HER gave a hindsight goal."""

    def add_episode(self, obs: np.ndarray, achieved: np.ndarray, desired: np.ndarray, actions: np.ndarray,
                    generated: bool = False, terminal: np.ndarray | None = None, demo: bool = False) -> None:
        """One episode: ``obs``/``achieved`` have T+1 rows (the last is the final observation), ``actions`` T.

        ``demo`` marks demonstrations (the expert dataset) for ``bc_weight``.
        """
        steps = len(actions)
        self._parts["terminal"].append(np.zeros(steps, np.float32) if terminal is None
                                       else np.asarray(terminal, np.float32))
        self._parts["demo"].append(np.full(steps, float(demo), np.float32))
        self.generated += steps if generated else 0
        self._parts["obs"].append(np.asarray(obs[:-1], np.float32))
        self._parts["next_obs"].append(np.asarray(obs[1:], np.float32))
        self._parts["action"].append(np.asarray(actions, np.float32))
        self._parts["next_achieved"].append(np.asarray(achieved[1:], np.float32))
        self._parts["desired"].append(np.broadcast_to(np.asarray(desired, np.float32), (steps, len(desired))))
        self._parts["episode"].append(np.full(steps, self.episodes))
        self.episodes += 1
        self._arrays = None

    def __len__(self) -> int:
        return sum(len(a) for a in self._parts["action"])

    def state_dict(self) -> dict:
        """The stored transitions (one tensor per field) and counters, for ``--resume``."""
        return {"arrays": {k: torch.from_numpy(np.concatenate(v)) for k, v in self._parts.items() if v},
                "episodes": self.episodes, "generated": self.generated, "relabelled": self.relabelled}

    def load_state_dict(self, state: dict) -> None:
        """What :meth:`state_dict` returned: sampling goes on exactly as from the saved buffer."""
        self._parts = {k: [state["arrays"][k].numpy()] if k in state["arrays"] else [] for k in self._parts}
        self.episodes, self.generated = int(state["episodes"]), int(state["generated"])
        self.relabelled = int(state["relabelled"])
        self._arrays = None

    def sample(self, batch_size: int, rng: np.random.Generator, her: HerConfig | None,
               compute_reward: Callable[[np.ndarray, np.ndarray, dict], np.ndarray]) -> dict[str, np.ndarray]:
        if self._arrays is None:
            self._arrays = {k: np.concatenate(v) for k, v in self._parts.items()}
            self._arrays["start"], self._arrays["end"] = episode_bounds(self._arrays["episode"])
        a = self._arrays
        rows = rng.integers(0, len(a["action"]), batch_size)
        labels = relabel(rows, a["start"], a["end"], a["next_achieved"], a["desired"], her or HerConfig(k=0), rng,
                         compute_reward)
        self.relabelled += int(labels["relabelled"].sum())
        done = a["terminal"][rows]
        if self.success_ends_episode:
            done = np.maximum(done, labels["reward"] > 0)
        return {"obs": a["obs"][rows], "next_obs": a["next_obs"][rows], "action": a["action"][rows],
                "goal": labels["goal"], "reward": labels["reward"], "done": done.astype(np.float32),
                "demo": a["demo"][rows]}
