"""Hybrid PPO and four-worker PPO (paper ``001_…`` §4.2–4.3, §5.2), from scratch or from a BC policy.

One loop serves both: collect ``update_every`` agent-steps (in this process or on Ray
workers, :mod:`train.rollouts`), compute GAE per reward channel, then ``epochs`` passes of
clipped-surrogate updates. Each head (the manoeuvre and every tactical head) has its own
probability ratio and its own advantage — the hybrid PPO judges both heads by its one critic,
the four-worker PPO each worker by its own critic on its own reward — and the heads' surrogate
losses are summed (§4.2: "the surrogate objective losses of two parts are also aggregated").

Defaults are the paper's §5.2 (horizon 250 per agent, an update every 4,000 steps, policy lr
3e-4, value lr 1e-3, tanh networks, std 0.3, 50 epochs), with the rest from CleanRL's PPO
(γ 0.99, λ 0.95, clip 0.2, gradient norm 0.5). Rewards are multiplied by ``reward_scale``
(0.01: hits of ±200/500 become ±2/5) for the critic's sake; every logged figure is unscaled.

``init`` starts from a BC or PPO policy (of this scenario, or another: see
:func:`~train.tactical_policy.transfer_state`); the critic then trains alone for
``critic_warmup`` updates (3) so the first actor steps follow a critic that knows the policy
(otherwise the first advantages are noise and wipe out what BC learned, §5.4), and there is no
entropy bonus unless asked for.

The run folder is :class:`train.run.Run`'s: ``metrics.jsonl`` has a row per episode, ``updates.jsonl``
one per update, ``policy.safetensors`` the latest policy and ``checkpoints/step-*.safetensors`` earlier ones.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from mghdata.errors import BadArgumentError
from mghdata.outputs import check_output
from mghdata.schema import (
    Device,
    Discount,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Probability,
    Seed,
    check_config,
)
from train.ppo_envs import CRITICS, FOUR_WORKER_REWARDS, BatchEnv, GymBatchEnv, TacticalBatchEnv
from train.progress import COLUMNS
from train.rollouts import Collectors, Rollout
from train.run import Run, torch_device
from train.tactical_policy import (
    ALGOS,
    WORKERS,
    TacticalActorCritic,
    load_policy,
    policy_file,
    save_policy,
    transfer_state,
)


@dataclass(kw_only=True)
class PPOConfig:
    output: str
    scenario: str | None = "a2g-3v2"
    """A tactical scenario (built-in name or YAML file), or None with ``env``."""
    env: str | None = None
    """A gymnasium env id with a Box action space instead of a scenario (e.g. Pendulum-v1)."""
    algo: Literal[ALGOS] = "hybrid"
    """``hybrid`` (§4.2) or ``four-worker`` (§4.3)."""
    steps: PositiveInt = 200_000
    """Agent-steps to train for (the x-axis of every curve)."""
    num_envs: PositiveInt = 16
    """Scenarios played at once, all workers together."""
    workers: PositiveInt = 1
    """Ray actors collecting rollouts (1: in this process, no Ray)."""
    ray_address: str | None = None
    """Join this Ray cluster (e.g. auto) instead of starting one."""
    update_every: PositiveInt = 4000
    """Agent-steps per update (paper: 4000)."""
    epochs: PositiveInt = 50
    """Passes over each batch (paper: 50)."""
    minibatches: PositiveInt = 4
    policy_lr: PositiveFloat = 3e-4
    value_lr: PositiveFloat = 1e-3
    gamma: Discount = 0.99
    gae_lambda: Probability = 0.95
    clip: PositiveFloat = 0.2
    target_kl: PositiveFloat | None = 0.05
    """Stop an update's epochs early once the approximate KL exceeds this (None: never)."""
    entropy_coef: NonNegativeFloat | None = None
    """Entropy bonus on the tactical heads (the manoeuvre's std is fixed). None: 0.01 from scratch, 0 with
    ``init`` (the bonus flattens the peaked heads BC learned faster than the rewards sharpen them)."""
    max_grad_norm: PositiveFloat = 0.5
    reward_scale: PositiveFloat = 0.01
    hidden: tuple[PositiveInt, ...] = (64, 64)
    std: PositiveFloat = 0.3
    learn_std: bool = False
    shared: bool = True
    """Parameter sharing between agents (one network); False: a network per agent."""
    critic: Literal[CRITICS] = "local"
    """``local`` (decentralised: the agent's own observation, as the paper) or ``central`` (global state)."""
    random_start: bool = False
    """Randomised starts (paper §5.2 trains RL from constant starts)."""
    max_steps: PositiveInt | None = None
    """Episode horizon per agent (None: the scenario's, 250)."""
    init: str | None = None
    """A BC or PPO run (or policy file) to start the actor from."""
    critic_warmup: NonNegativeInt | None = None
    """Updates that train only the critic first (None: 3 with ``init``, else 0)."""
    checkpoint_every: PositiveInt = 10
    """Updates between checkpoints."""
    seed: Seed = 0
    """Seeds numpy and torch: the same seed trains the same run on the same machine."""
    device: Device = "cpu"
    """Where the updates run: cpu, cuda or auto (rollouts are always played on the CPU; the networks are small)."""
    threads: PositiveInt = 1
    """Torch intra-op threads. 1: the networks are 64-wide MLPs; on a busy 2-core machine two threads made each
    minibatch step 7.7x slower (382 vs 49 ms, four-worker a2g-3v2 beside the test suite)."""
    wandb: bool = False
    """Also log to Weights & Biases in offline mode (inside the run folder)."""
    smoothing: PositiveInt = 20
    """Episodes in the moving average shown in the progress bar and the summary."""

    def __post_init__(self) -> None:
        check_config(self)
        if (self.scenario is None) == (self.env is None):
            raise BadArgumentError("give either --scenario (tactical) or --env (a gymnasium id)")
        if self.env is not None and self.algo != "hybrid":
            raise BadArgumentError("--algo four-worker needs a tactical --scenario")
        if self.num_envs % self.workers:
            raise BadArgumentError(f"--num-envs {self.num_envs} must be a multiple of --workers {self.workers}")

    @property
    def warmup_updates(self) -> int:
        return (3 if self.init else 0) if self.critic_warmup is None else self.critic_warmup

    @property
    def entropy(self) -> float:
        return (0.0 if self.init else 0.01) if self.entropy_coef is None else self.entropy_coef


def make_batch_env(cfg: PPOConfig, num_envs: int) -> BatchEnv:
    if cfg.env is not None:
        return GymBatchEnv(cfg.env, num_envs)
    return TacticalBatchEnv(cfg.scenario, num_envs, cfg.algo, cfg.critic, cfg.random_start, cfg.max_steps)


# --- the algorithm -------------------------------------------------------------------------------------

def gae(r: Rollout, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns (T, B, A, K) by generalised advantage estimation, per channel."""
    T = len(r.rewards)
    adv = np.zeros_like(r.values)
    last = np.zeros_like(r.last_values)
    for t in reversed(range(T)):
        next_value = r.last_values if t == T - 1 else r.values[t + 1]
        alive = (~r.dones[t]).astype(np.float32)[:, None, None]
        delta = r.rewards[t] + gamma * next_value * alive - r.values[t]
        last = delta + gamma * lam * alive * last
        adv[t] = last
    return adv, adv + r.values


def ppo_update(model: TacticalActorCritic, optimiser: torch.optim.Optimizer, r: Rollout, adv: np.ndarray,
               returns: np.ndarray, cfg: PPOConfig, rng: np.random.Generator, train_actor: bool = True) -> dict:
    """``cfg.epochs`` passes of minibatch updates over rollout ``r``; mean losses and diagnostics."""
    T, B, A = r.obs.shape[:3]
    rows = T * B
    device = next(model.parameters()).device

    def flat(x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x.reshape(rows, A, *x.shape[3:]), dtype=dtype, device=device)

    obs, mask, critic = flat(r.obs), flat(r.mask, torch.int8), flat(r.critic)
    raw, tactical = flat(r.raw_manoeuvre), flat(r.tactical, torch.long)
    old_logp, adv_t, ret_t = flat(r.logp), flat(adv), flat(returns)
    head_adv = adv_t[..., model.spec.channel_of_head()]          # (rows, A, heads)
    size = max(rows // cfg.minibatches, 1)
    sums: dict[str, float] = {}
    count = 0
    for _ in range(cfg.epochs):
        kls = []
        order = torch.as_tensor(rng.permutation(rows), device=device)
        for start in range(0, rows - size + 1, size):
            mb = order[start:start + size]
            heads = model.heads(obs[mb], mask[mb] if mask.shape[-1] else None)
            n = len(mb) * A
            logp = heads.log_prob(raw[mb].reshape(n, -1), tactical[mb].reshape(n, -1))
            ratio = (logp - old_logp[mb].reshape(n, -1)).exp()
            a = head_adv[mb].reshape(n, -1)
            a = (a - a.mean(0)) / (a.std(0) + 1e-8)
            surrogate = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean(0)
            value = model.values(critic[mb])
            value_loss = 0.5 * ((value - ret_t[mb]) ** 2).mean()
            entropy = heads.entropy()[:, 1:].sum(-1).mean() if heads.logits else torch.zeros((), device=device)
            policy_loss = surrogate.sum() - cfg.entropy * entropy
            loss = value_loss + (policy_loss if train_actor else 0.0)
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
            optimiser.step()
            with torch.no_grad():
                log_ratio = logp - old_logp[mb].reshape(n, -1)
                kl = ((ratio - 1) - log_ratio).mean().item()
                kls.append(kl)
                stats = {"value_loss": value_loss.item(), "entropy": entropy.item(), "approx_kl": kl,
                         "clip_fraction": ((ratio - 1).abs() > cfg.clip).float().mean().item(),
                         **{f"policy_loss/{h}": v.item() for h, v in zip(_head_names(model), surrogate)}}
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
        if train_actor and cfg.target_kl is not None and np.mean(kls) > cfg.target_kl:
            break
    out = {k: v / max(count, 1) for k, v in sums.items()}
    with torch.no_grad():
        v = r.values.reshape(-1)
        out["explained_variance"] = float(1 - np.var(returns.reshape(-1) - v) / (np.var(returns.reshape(-1)) + 1e-8))
    out["minibatch_updates"] = count
    return out


def _head_names(model: TacticalActorCritic) -> list[str]:
    n = model.spec.n_heads
    if n == len(WORKERS):
        return list(WORKERS)
    return ["manoeuvre", *("tactical" if n == 2 else f"tactical{i}" for i in range(n - 1))]


def make_optimiser(model: TacticalActorCritic, cfg: PPOConfig) -> torch.optim.Optimizer:
    """Adam with the paper's two learning rates: policy 3e-4, value 1e-3. ``foreach``: one kernel per step over all
    the heads' tensors instead of one per tensor (the update makes 200 steps of many small tensors each)."""
    return torch.optim.Adam([{"params": model.actor_parameters(), "lr": cfg.policy_lr},
                             {"params": model.critic_parameters(), "lr": cfg.value_lr}], eps=1e-5, foreach=True)


def initial_model(cfg: PPOConfig, env: BatchEnv) -> tuple[TacticalActorCritic, dict]:
    """A fresh actor-critic for ``env``, started from ``cfg.init`` when given; facts about the start."""
    spec = env.policy_spec(cfg.hidden, cfg.std, cfg.learn_std, cfg.shared)
    torch.manual_seed(cfg.seed)
    model = TacticalActorCritic(spec)
    if not cfg.init:
        return model, {}
    source, meta = load_policy(cfg.init)
    s = source.spec
    same = (s.obs_size, s.tactical_sizes, s.action_dim) == (spec.obs_size, spec.tactical_sizes, spec.action_dim)
    skipped = transfer_state(source, model)
    return model, {"init": str(cfg.init), "init_stage": meta.get("stage", "?"), "init_scenario":
                   s.extra.get("scenario"), "init_transfer": not same, "init_not_copied": skipped}


# --- the run -------------------------------------------------------------------------------------------

def _tag(key: str, losses: set[str]) -> str:
    """The TensorBoard tag of an update row's entry (CleanRL's groups)."""
    if key.startswith("episode/"):
        return f"charts/episodic_{key.removeprefix('episode/')}"
    return f"losses/{key}" if key in losses else f"charts/{key}"


def _save(run: Run, model: TacticalActorCritic, optimiser: torch.optim.Optimizer, state: dict, cfg: PPOConfig,
          checkpoint: bool) -> None:
    facts = {"stage": "ppo", "algo": cfg.algo, "steps": state["steps"]}
    if checkpoint:
        save_policy(run.checkpoints / f"step-{state['steps']:09d}.safetensors", model, **facts)
    save_policy(run.path / "policy.safetensors", model, **facts)
    run.save_trainer({"model": model.state_dict(), "optimiser": optimiser.state_dict(), **state})


def train(cfg: PPOConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train into ``cfg.output`` (or continue it with ``resume``, to ``cfg.steps``); returns the run folder.
    Ctrl-C saves first."""
    from rich.progress import Progress, TextColumn

    if not resume:
        check_output(cfg.output, overwrite)
    device = torch_device(cfg.device)
    torch.set_num_threads(cfg.threads)
    probe = make_batch_env(cfg, 1)
    model, facts = initial_model(cfg, probe)
    model.to(device)
    optimiser = make_optimiser(model, cfg)
    extra = {"worker_rewards": FOUR_WORKER_REWARDS} if cfg.algo == "four-worker" else {}
    run = Run(cfg, overwrite=overwrite, resume=resume, provenance={**facts, **extra},
              inputs={"init": policy_file(cfg.init) if cfg.init else None}, budget="steps")
    with run:
        state = {"steps": 0, "updates": 0, "episodes": 0}
        if resume:
            saved = run.load_trainer(device)
            run.restore(saved, model=model, optimiser=optimiser)
            state = {k: int(saved[k]) for k in state}
            run.rewind("steps", state["steps"], ("metrics", "updates"), step=state["steps"] + 1)
        wandb = None
        if cfg.wandb:
            import wandb as wandb_module

            wandb = wandb_module.init(mode="offline", dir=str(run.path), project="mghdata", config=asdict(cfg),
                                      name=run.path.name, resume="allow")
        n_agents = probe.policy_spec(cfg.hidden, cfg.std, cfg.learn_std, cfg.shared).n_agents
        horizon = math.ceil(cfg.update_every / (cfg.num_envs * n_agents))
        collectors = Collectors(partial(make_batch_env, cfg), cfg.num_envs, cfg.workers, model.spec,
                                cfg.seed + state["updates"] * 7919, cfg.gamma, cfg.ray_address)
        rng = np.random.default_rng([cfg.seed, state["updates"]])
        recent: deque[dict] = deque(maxlen=cfg.smoothing)
        started, steps_at_start = time.time(), state["steps"]
        columns = (*COLUMNS, TextColumn("{task.fields[status]}"))
        interrupted = False
        try:
            with Progress(*columns, disable=not progress) as bar:
                task = bar.add_task(f"ppo {cfg.algo}", total=cfg.steps, completed=state["steps"], status="")
                while state["steps"] < cfg.steps:
                    tick = time.time()
                    weights = {k: v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()}
                    rollout, episodes = collectors.collect(weights, horizon)
                    collect_s = time.time() - tick
                    rollout.rewards *= cfg.reward_scale
                    adv, returns = gae(rollout, cfg.gamma, cfg.gae_lambda)
                    warming = state["updates"] < cfg.warmup_updates
                    stats = ppo_update(model, optimiser, rollout, adv, returns, cfg, rng, train_actor=not warming)
                    state["steps"] += rollout.steps
                    state["updates"] += 1
                    for i, episode in enumerate(episodes):
                        run.log({"episode": state["episodes"] + i, "steps": state["steps"], **episode})
                    state["episodes"] += len(episodes)
                    recent.extend(episodes)
                    row = {"update": state["updates"], "steps": state["steps"], "critic_warmup": warming,
                           "episodes": len(episodes), "collect_s": round(collect_s, 3),
                           "update_s": round(time.time() - tick - collect_s, 3),
                           "agent_steps_per_s": round(rollout.steps / (time.time() - tick), 1), **stats}
                    for key in ("return", "enemy_hit", "own_hit"):
                        values = [e[key] for e in episodes if key in e]
                        if values:
                            row[f"episode/{key}"] = float(np.mean(values))
                    run.log(row, "updates")
                    losses = set(stats) - {"minibatch_updates"}
                    run.scalars(state["steps"], {_tag(k, losses): v for k, v in row.items()
                                                 if k not in ("steps", "update") and isinstance(v, int | float)})
                    if wandb is not None:
                        wandb.log(row, step=row["steps"])
                    if state["updates"] % cfg.checkpoint_every == 0:
                        _save(run, model, optimiser, state, cfg, checkpoint=True)
                    bar.update(task, completed=min(state["steps"], cfg.steps), status=_status(recent))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            collectors.close()
        _save(run, model, optimiser, state, cfg, checkpoint=True)
        wall = time.time() - started
        run.finish({"steps": state["steps"], "updates": state["updates"], "episodes": state["episodes"],
                    "wall_time_s": round(wall, 1),
                    "agent_steps_per_s": round((state["steps"] - steps_at_start) / wall, 1),
                    "interrupted": interrupted, **_smoothed(recent), **facts})
        if wandb is not None:
            wandb.finish()
        if interrupted:
            raise KeyboardInterrupt
        return run.path


def _smoothed(recent: deque[dict]) -> dict:
    out = {}
    for key in ("return", "enemy_hit", "own_hit"):
        values = [e[key] for e in recent if key in e]
        if values:
            out[f"final_{key}"] = round(float(np.mean(values)), 2)
    outcomes = [e["outcome"] for e in recent if "outcome" in e]
    if outcomes:
        out["final_win_rate"] = round(outcomes.count("win") / len(outcomes), 3)
    return out


def _status(recent: deque[dict]) -> str:
    s = _smoothed(recent)
    if "final_enemy_hit" in s:
        return f"enemy-hit {s['final_enemy_hit']:.0f} own-hit {s['final_own_hit']:.0f}"
    return f"return {s['final_return']:.1f}" if s else ""
