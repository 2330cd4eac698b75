"""``mghdata train a2c``: synchronous advantage actor-critic (dissertation Appendix A, Algorithm 2).

One coordinator steps ``workers`` environments together with the newest
weights, and every ``update_every`` steps makes one gradient step from all
their n-step returns: actor loss ``-log pi(a|s) (R - V(s))`` minus an entropy
bonus, critic loss ``(R - V(s))^2``, gradients clipped to ``max_grad_norm``.

A time-limit truncation bootstraps from the value of the last observation
(the episode did not end, the clock did); a true termination does not.
Deterministic for a seed on one machine: environment seeds, weights and
action sampling all come from it. ``resume`` continues from the last
checkpoint with fresh episodes (an environment's state is not saved).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from train.discrete import (
    EpisodeLog,
    RLConfig,
    build_model,
    count_parameters,
    env_dims,
    episode_extras,
    make_env,
    sample_actions,
    set_learning_rate,
)
from train.progress import episode_progress


def nstep_returns(rewards: np.ndarray, terminated: np.ndarray, bootstrap: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted n-step returns over a (steps, envs) rollout.

    ``bootstrap[t]`` is the value to continue from after step t where the episode
    was cut there (truncation) or the rollout ends; ``terminated[t]`` zeroes it.
    """
    steps = rewards.shape[0]
    returns = np.zeros_like(rewards)
    running = bootstrap[-1]
    for t in reversed(range(steps)):
        if t < steps - 1:
            running = np.where(np.isnan(bootstrap[t]), running, bootstrap[t])
        running = rewards[t] + gamma * np.where(terminated[t], 0.0, running)
        returns[t] = running
    return returns


def actor_critic_loss(model: torch.nn.Module, obs: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor,
                      entropy_coef: float) -> tuple[torch.Tensor, dict]:
    """The A2C/A3C loss of one batch of (s, a, R): policy gradient, value regression, entropy bonus."""
    logits, values = model(obs)
    log_probs = torch.log_softmax(logits, -1)
    advantage = returns - values
    policy_loss = -(log_probs.gather(1, actions[:, None]).squeeze(1) * advantage.detach()).mean()
    value_loss = advantage.pow(2).mean()
    entropy = -(log_probs.exp() * log_probs).sum(-1).mean()
    loss = policy_loss + 0.5 * value_loss - entropy_coef * entropy
    return loss, {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(), "entropy": entropy.item()}


def train(cfg: RLConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train A2C (``resume``: continue the run folder ``cfg.output`` to ``cfg.episodes``); returns the run folder."""
    torch.manual_seed(cfg.seed)
    device = torch.device(cfg.device)
    envs = [make_env(cfg) for _ in range(cfg.workers)]
    n_obs, n_actions = env_dims(envs[0])
    with EpisodeLog(cfg, overwrite, resume) as run, episode_progress(cfg.episodes, "a2c", progress) as advance:
        model = build_model(cfg, n_obs, n_actions).to(device)
        optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        rng = np.random.default_rng(cfg.seed)
        seeds = [cfg.seed * 1000 + i for i in range(cfg.workers)]
        if resume:
            run.resume(model=model, optimiser=optimiser, rng=rng)
            seeds = rng.integers(2**31, size=cfg.workers).tolist()  # fresh episodes, not the first ones again
            advance(run.episodes)
        obs = np.stack([env.reset(seed=seeds[i])[0] for i, env in enumerate(envs)])
        episode_return = np.zeros(cfg.workers)
        shape = (cfg.update_every, cfg.workers)

        def tensor(array: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.asarray(array, dtype=np.float32)).to(device)

        while run.episodes < cfg.episodes:
            batch_obs = np.empty((*shape, *obs.shape[1:]), dtype=np.float32)
            actions = np.empty(shape, dtype=np.int64)
            rewards = np.empty(shape)
            terminated = np.zeros(shape, dtype=bool)
            bootstrap = np.full(shape, np.nan)
            finished: list[tuple[float, dict]] = []
            for t in range(cfg.update_every):
                with torch.no_grad():
                    act = sample_actions(model.actor(tensor(obs)), rng)
                batch_obs[t], actions[t] = obs, act
                for i, env in enumerate(envs):
                    next_obs, reward, term, trunc, info = env.step(int(act[i]))
                    rewards[t, i], terminated[t, i] = reward, term
                    episode_return[i] += reward
                    if term or trunc:
                        if trunc and not term:
                            with torch.no_grad():
                                bootstrap[t, i] = float(model.critic(tensor(next_obs)[None])[0, 0])
                        finished.append((float(episode_return[i]), info))
                        episode_return[i] = 0.0
                        next_obs, _ = env.reset()
                    obs[i] = next_obs
            with torch.no_grad():
                last = model.critic(tensor(obs)).squeeze(-1).cpu().numpy()
            bootstrap[-1] = np.where(np.isnan(bootstrap[-1]), last, bootstrap[-1])
            returns = nstep_returns(rewards, terminated, bootstrap, cfg.gamma)
            loss, stats = actor_critic_loss(
                model, tensor(batch_obs.reshape(-1, *obs.shape[1:])),
                torch.from_numpy(actions.reshape(-1)).to(device), tensor(returns.reshape(-1)), cfg.entropy_coef)
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
            set_learning_rate(optimiser, cfg, run.episodes)
            optimiser.step()
            for ret, info in finished:
                if run.episodes >= cfg.episodes:
                    break
                if run.log_episode(ret, {**episode_extras(info), **stats}, losses=stats):
                    run.save(model, n_obs, n_actions, {"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                                                       "rng": rng.bit_generator.state})
                advance()
        params = count_parameters(model)
        return run.finish(model_parameters=params, training_parameters=params)
