"""``mghdata train adqn``: asynchronous double-DQN (dissertation Appendix A, Algorithm 3, with eq. 3.5).

Each worker acts epsilon-greedily on its local copy of the shared Q network,
and for each step computes the double-Q target (eq. 3.5): the local main
network picks ``argmax_a Q(s', a)``, the shared target network values it. The
squared errors of ``update_every`` steps make one gradient push; the server
copies the main network into the target every ``target_update`` global steps.
Epsilon anneals from 1 to a per-worker final value (0.1, 0.01 or 0.5 by worker
index, as Mnih et al. 2016) over the first ``epsilon_decay`` of the episodes.
A time-limit truncation still bootstraps; only a termination does not.
``q_target="n-step"`` is Mnih et al. 2016's asynchronous n-step Q-learning instead: each step's target sums
the discounted rewards to the end of its ``update_every``-step rollout (or its episode) and bootstraps there
with the same double-Q value, so a move's effect reaches its Q value without ``n`` rounds of bootstrapping.
``advantage_learning`` (alpha > 0) subtracts ``alpha * (V(s) - Q(s, a))`` from every target, both by the target
network (Baird's advantage learning as Bellemare et al. 2016 state it): a non-greedy action's value is pushed
below the greedy one's, so a greedy policy whose moves differ by little stops flipping with the approximation
error.
``resume`` continues from the last checkpoint's main and target networks (and the averaged policy),
optimiser and step counter; epsilon follows the restored episode count.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from train.a2c import nstep_returns
from train.async_workers import Reply, Worker, load_arrays, run_async
from train.discrete import RLConfig, build_model


def double_q_values(next_obs: torch.Tensor, main: torch.nn.Module, target: torch.nn.Module) -> torch.Tensor:
    """Q_target(s', argmax_a Q_main(s', a)): the double-Q value of each next state (eq. 3.5)."""
    with torch.no_grad():
        best = main(next_obs).argmax(-1, keepdim=True)
        return target(next_obs).gather(1, best).squeeze(1)


def double_q_targets(rewards: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor,
                     main: torch.nn.Module, target: torch.nn.Module, gamma: float) -> torch.Tensor:
    """y = r + gamma * Q_target(s', argmax_a Q_main(s', a)), and y = r at a termination (eq. 3.5)."""
    return rewards + gamma * double_q_values(next_obs, main, target) * (~terminated).float()


def action_gap_correction(obs: torch.Tensor, actions: torch.Tensor, main: torch.nn.Module,
                          target: torch.nn.Module, alpha: float) -> torch.Tensor:
    """alpha * (V(s) - Q(s, a)) by the target network, V(s) its value of the main network's greedy action (>= 0
    when the two networks agree); subtracted from the targets it is advantage learning (Bellemare et al. 2016)."""
    with torch.no_grad():
        q = target(obs)
        greedy = q.gather(1, main(obs).argmax(-1, keepdim=True)).squeeze(1)
        return alpha * (greedy - q.gather(1, actions[:, None]).squeeze(1))


def nstep_double_q_targets(rewards: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor,
                           episode_ends: torch.Tensor, main: torch.nn.Module, target: torch.nn.Module,
                           gamma: float) -> torch.Tensor:
    """n-step targets over one rollout: rewards summed to the rollout's or the episode's end, then the double-Q
    value of the state reached there (none after a termination)."""
    values = double_q_values(next_obs, main, target).numpy().astype(np.float64)
    cut = episode_ends.numpy().copy()
    cut[-1] = True
    bootstrap = np.where(cut, values, np.nan)
    returns = nstep_returns(rewards.numpy()[:, None], terminated.numpy()[:, None], bootstrap[:, None], gamma)
    return torch.from_numpy(returns[:, 0].astype(np.float32))


class ADQNWorker(Worker):
    def __init__(self, cfg: RLConfig, index: int, resumed_at: int = 0) -> None:
        super().__init__(cfg, index, resumed_at)
        self.target = build_model(cfg, self.n_obs, self.n_actions)
        self.epsilon_final = cfg.epsilon_finals[index % len(cfg.epsilon_finals)]
        self.global_episodes = 0

    def receive(self, reply: Reply) -> None:
        super().receive(reply)
        if reply.target is not None:
            load_arrays(self.target, reply.target)
            self.target_version = reply.target_version
        self.global_episodes = reply.episodes

    def epsilon(self) -> float:
        span = max(1.0, self.cfg.epsilon_decay * self.cfg.episodes)
        fraction = min(1.0, self.global_episodes / span)
        return 1.0 + fraction * (self.epsilon_final - 1.0)

    def rollout(self, reply: Reply) -> tuple[list[np.ndarray], int, list[tuple[float, dict]], dict[str, float]]:
        obs, actions, rewards, next_obs, terminated, ends, finished = [], [], [], [], [], [], []
        epsilon = self.epsilon()
        for _ in range(self.cfg.update_every):
            x = torch.as_tensor(np.asarray(self.obs, dtype=np.float32))
            if self.rng.random() < epsilon:
                action = int(self.rng.integers(self.n_actions))
            else:
                with torch.no_grad():
                    action = int(self.local(x[None]).argmax(-1))
            nxt, reward, term, _, episode = self.step_env(action)
            obs.append(x)
            actions.append(action)
            rewards.append(reward)
            next_obs.append(torch.as_tensor(np.asarray(nxt, dtype=np.float32)))
            terminated.append(term)
            ends.append(episode is not None)
            if episode is not None:
                finished.append(episode)
        obs_t = torch.stack(obs)
        r, s_next, term = torch.tensor(rewards, dtype=torch.float32), torch.stack(next_obs), torch.tensor(terminated)
        if self.cfg.q_target == "n-step":
            y = nstep_double_q_targets(r, s_next, term, torch.tensor(ends), self.local, self.target, self.cfg.gamma)
        else:
            y = double_q_targets(r, s_next, term, self.local, self.target, self.cfg.gamma)
        taken = torch.tensor(actions)
        if self.cfg.advantage_learning:
            y = y - action_gap_correction(obs_t, taken, self.local, self.target, self.cfg.advantage_learning)
        q = self.local(obs_t).gather(1, taken[:, None]).squeeze(1)
        loss = F.smooth_l1_loss(q, y) if self.cfg.q_loss == "huber" else F.mse_loss(q, y)
        return self.gradients(loss), len(rewards), finished, {"q_loss": loss.item()}


def train(cfg: RLConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train ADQN (``resume``: continue the run folder ``cfg.output`` to ``cfg.episodes``); returns the run folder."""
    return run_async(cfg, ADQNWorker, use_target=True, overwrite=overwrite, progress=progress, resume=resume)
