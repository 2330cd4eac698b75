"""``mghdata train a3c``: asynchronous advantage actor-critic (dissertation Appendix A, Algorithm 1).

Each worker copies the global actor and critic, acts for up to ``update_every``
steps or to the end of its episode, computes the n-step-return actor-critic
gradients on its local copy (the same loss as A2C) and pushes them to the
shared model, which applies them at once and sends back its weights. Workers
run concurrently (threads or Ray actors, see :mod:`train.async_workers`).
``resume`` continues from the last checkpoint's shared model and optimiser.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from train.a2c import actor_critic_loss, nstep_returns
from train.async_workers import Reply, Worker, run_async
from train.discrete import RLConfig, sample_actions


class A3CWorker(Worker):
    def rollout(self, reply: Reply) -> tuple[list[np.ndarray], int, list[tuple[float, dict]], dict[str, float]]:
        obs, actions, rewards = [], [], []
        finished, bootstrap, terminated = [], 0.0, False
        for _ in range(self.cfg.update_every):
            x = torch.as_tensor(np.asarray(self.obs, dtype=np.float32))[None]
            with torch.no_grad():
                action = int(sample_actions(self.local.actor(x), self.rng)[0])
            obs.append(x[0])
            actions.append(action)
            next_obs, reward, terminated, truncated, episode = self.step_env(action)
            rewards.append(reward)
            if episode is not None:
                finished.append(episode)
                if truncated and not terminated:
                    bootstrap = self._value(next_obs)
                break
        else:
            bootstrap = self._value(self.obs)
        steps = len(rewards)
        boot = np.full((steps, 1), np.nan)
        boot[-1] = bootstrap
        term = np.zeros((steps, 1), dtype=bool)
        term[-1] = terminated
        returns = nstep_returns(np.array(rewards)[:, None], term, boot, self.cfg.gamma)[:, 0]
        loss, stats = actor_critic_loss(self.local, torch.stack(obs), torch.tensor(actions),
                                        torch.from_numpy(returns.astype(np.float32)), self.cfg.entropy_coef)
        return self.gradients(loss), steps, finished, stats

    def _value(self, obs: np.ndarray) -> float:
        with torch.no_grad():
            return float(self.local.critic(torch.as_tensor(np.asarray(obs, dtype=np.float32))[None])[0, 0])


def train(cfg: RLConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train A3C (``resume``: continue the run folder ``cfg.output`` to ``cfg.episodes``); returns the run folder."""
    return run_async(cfg, A3CWorker, use_target=False, overwrite=overwrite, progress=progress, resume=resume)
