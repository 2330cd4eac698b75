"""``mghdata train ddpg``: MGH (model-based DDPG + GAN + HER, the paper's Algorithm 2) and its baselines.

One loop, four variants (switches, not copies):

=========  ===  =====================
variant    HER  world-model transitions
=========  ===  =====================
ddpg       no   no
ddpg-her   yes  no
ddpg-gan   no   yes
mgh        yes  yes
=========  ===  =====================

:func:`train` is Algorithm 2 step by step, each step a function of the loop's :class:`MghState`. Where this
differs from the paper: the world model is a pre-trained ``train gan`` run (line 6); its rollouts start from
real frames after each flight rather than at every real step (lines 14-15; ``horizon=1`` is the paper's
one-step prediction); HER relabels goals when batches are drawn (lines 23-27). Every real transition flown is
counted (``real_samples``, the x-axis of every curve); ``--offline`` flies none.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import yaml

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.lerobot.transitions import Transitions, load_transitions
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.evaluation import HELD_OUT_SEED, fly_policy
from mghdata.quadroom.target import DESIRED_GOAL, sparse_reward
from mghdata.schema import (
    Discount,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Probability,
    Seed,
)
from train.curves import best_evaluation, convergence
from train.ddpg import DDPG, DDPGConfig, EpisodeBuffer
from train.gan import OnlineGan
from train.goal_policy import ACTION_DIM, GOAL_DIM, FrameEncoder, GoalPolicy, fit_encoder
from train.her import STRATEGIES, HerConfig
from train.progress import episode_progress
from train.run import Run, config_dict, input_hash, torch_device
from train.world_model import Normaliser, WorldModel

VARIANTS = {"ddpg": (False, False), "ddpg-her": (True, False), "ddpg-gan": (False, True), "mgh": (True, True)}
"""variant -> (HER, world-model transitions)."""

KEPT_POLICY = "policy.safetensors"
TRAINER_FORMAT = 1
RESUMABLE = ("real_samples", "offline_rounds", "output", "threads", "device")
"""Settings ``--resume`` may change: the budget, and where and how fast it runs."""


@dataclass(frozen=True, kw_only=True)
class MghConfig(DDPGConfig):
    """The DDPG settings (inherited) and the MGH loop's; one set for every variant."""

    dataset: str
    """LeRobot dataset of expert QuadRoom flights: the replay buffer's start."""
    output: str
    variant: Literal[tuple(VARIANTS)] = "mgh"
    """mgh (HER + world-model transitions), ddpg, ddpg-her or ddpg-gan."""
    world_model: str | None = None
    """A ``train gan`` run folder (needed by ddpg-gan and mgh)."""
    real_samples: PositiveInt = 10_000
    """Budget of real transitions flown while training."""
    offline: bool = False
    """Fly nothing: learn from the dataset (and the model) for ``offline_rounds`` rounds."""
    offline_rounds: PositiveInt = 100
    max_steps: PositiveInt = 100
    """Episode time limit, in control ticks (20 s at 5 Hz)."""
    her_strategy: Literal[STRATEGIES] = "future"
    her_k: NonNegativeInt = 4
    updates_per_episode: NonNegativeInt = 40
    pretrain_updates: NonNegativeInt = 1000
    """Actor-critic updates on the dataset before the first flight (Algorithm 2 line 7)."""
    pretrain_q_filter: bool = False
    """Q-filter the behaviour cloning while pre-training too; off by default, as the critic is still untrained
    then (measurements: bench/measured/config-notes.md)."""
    encoder_epochs: NonNegativeInt = 8
    encoder_features: PositiveInt = 64
    model_rollouts: NonNegativeInt = 32
    """Imagined rollouts per episode (ddpg-gan, mgh)."""
    horizon: PositiveInt = 3
    """Steps of each imagined rollout (Algorithm 2's one-step prediction is 1)."""
    gan_updates: NonNegativeInt = 1
    """Adversarial steps of the world model on real data per episode (lines 18-22); 0 freezes it."""
    gan_batch: PositiveInt = 64
    eval_every: PositiveInt = 1000
    """Real samples between closed-loop evaluations (``offline``: rounds)."""
    eval_episodes: PositiveInt = 20
    """Held-out episodes flown per evaluation."""
    success_threshold: Probability = 0.9
    """Success rate that counts as converged (see ``train.curves.convergence``)."""
    keep_best: bool = True
    """The run's policy is its best evaluation (the latest of equals), as Stable-Baselines3's EvalCallback
    keeps a best model: the curves oscillate, and the last checkpoint may be a trough. False keeps the last."""
    q_filter: bool = False
    """Q-filter the behaviour cloning after pre-training (Nair et al.'s protocol); off by default, as cloning
    every expert action kept fine-tuning steadier (measurements: bench/measured/config-notes.md)."""
    bc_weight: NonNegativeFloat = 2.0
    """Behaviour cloning of the expert rows (Nair et al. 2018): keeps the actor near the demonstrations
    while the critic's gradient improves on them; 0 is the paper's plain DDPG."""
    actor_lr: PositiveFloat = 1e-4
    """DDPG's (Lillicrap et al.) actor rate; the HER paper's 1e-3 was unstable here
    (bench/measured/config-notes.md)."""
    tau: Discount = 0.01
    policy_average: Probability = 0.0
    """Evaluate and keep an average of the actor's recent weights (``DDPG.actor_average``, at this rate) rather
    than its latest, to smooth the dips between evaluations; flights use the latest; 0 is off."""
    seed: Seed = 0
    """Seeds numpy and torch: the same seed trains the same run on the same machine."""
    threads: PositiveInt = 2
    device: str = "cpu"
    """Where the networks run: the CPU only (small MLPs; the frame encoder and evaluation are CPU code)."""

    def __post_init__(self) -> None:
        super().__post_init__()  # every field against its declaration
        if VARIANTS[self.variant][1] and not self.world_model:
            raise BadArgumentError(f"--variant {self.variant} uses world-model transitions: give --world-model RUN")
        if self.device != "cpu":
            raise BadArgumentError(f"--device {self.device}: train ddpg runs on the CPU only (small MLPs)")

    @property
    def her(self) -> HerConfig | None:
        return HerConfig(self.her_strategy, self.her_k) if VARIANTS[self.variant][0] else None

    @property
    def uses_model(self) -> bool:
        return VARIANTS[self.variant][1]


@dataclass
class MghState:
    """Everything the loop reads and changes: each step of Algorithm 2 is a function of it, and it is what a
    trainer checkpoint saves (:func:`trainer_state`) and ``--resume`` restores (:func:`restore`)."""

    data: Transitions
    """The expert dataset, then (world-model variants) the real flights appended: the GAN trains on them."""
    model: WorldModel | None
    online_gan: OnlineGan | None
    encoder: FrameEncoder
    normaliser: Normaliser
    agent: DDPG
    policy: GoalPolicy
    buffer: EpisodeBuffer
    rng: np.random.Generator
    encoder_loss: list[float]
    dataset_frames: int
    dataset_transitions: int
    started: float
    """``time.time()`` at the run's start, less the time spent before a resume."""
    real: int = 0
    episode: int = 0
    next_eval: int = 0
    gan_steps: int = 0
    updates: int = 0
    update_time: float = 0.0
    kept_at: int | None = None
    evals: list[dict] = field(default_factory=list)


def reward(achieved: np.ndarray, desired: np.ndarray, info: dict) -> np.ndarray:
    return sparse_reward(achieved, desired)


def train(cfg: MghConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train one variant into ``cfg.output`` (``resume``: go on from its last evaluation to this budget); returns
    the run folder. Ctrl-C keeps the policy and writes the summary."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    data, model, online_gan = load_inputs(cfg)  # line 6: G and D come trained (a `train gan` run)
    run = open_run(cfg, data, overwrite, resume)
    with run:  # an error or a signal before the first checkpoint leaves no run folder
        if resume:
            state = restore(cfg, run, data, model, online_gan, rng)
        else:
            state = initialise(cfg, data, model, online_gan, rng, run.started)  # lines 1-5
            pretrain(state, cfg)  # line 7
        env = QuadRoomEnv(image_size=state.encoder.image_size, max_steps=cfg.max_steps)
        total = cfg.offline_rounds if cfg.offline else cfg.real_samples
        interrupted = False
        try:
            if not resume:
                state.next_eval = cfg.eval_every
                evaluate(state, run, cfg)  # the curve starts at 0 real samples
            with episode_progress(total, f"training {cfg.variant}", progress) as advance:
                advance(_done(state, cfg))
                while _done(state, cfg) < total:  # line 8: for each episode
                    row: dict = {"episode": state.episode + 1}
                    if not cfg.offline:
                        row.update(fly_real_episode(state, cfg, env))  # lines 9-13 (and 16)
                    if state.model is not None:
                        row.update(imagine(state, cfg))  # lines 14-15
                        row.update(update_gan(state, cfg))  # lines 18-22
                    row.update(learn(state, cfg, cfg.updates_per_episode, cfg.q_filter))  # lines 23-33
                    state.episode += 1
                    log_episode(state, run, cfg, row)
                    advance(row.get("steps", 1))
                    if _done(state, cfg) >= state.next_eval:
                        state.next_eval += cfg.eval_every
                        evaluate(state, run, cfg)
            if not state.evals or state.evals[-1]["episode"] != state.episode:
                evaluate(state, run, cfg)  # the curve ends at the budget
        except KeyboardInterrupt:
            interrupted = True
        if not cfg.keep_best or state.kept_at is None:
            state.policy.save(run.checkpoints / KEPT_POLICY, {"real_samples": state.real})
            state.kept_at = state.real
        run.finish(summarise(state, cfg, interrupted))
    if interrupted:
        raise KeyboardInterrupt
    return run.path


def load_inputs(cfg: MghConfig) -> tuple[Transitions, WorldModel | None, OnlineGan | None]:
    """The expert dataset and, for ddpg-gan and mgh, the world model (with its GAN, to go on training it)."""
    data = load_transitions(cfg.dataset)
    if data.images.shape[1] != data.images.shape[2] or data.images.shape[1] % 16:
        raise BadInputError(f"has {data.images.shape[1]}x{data.images.shape[2]} images; the policy needs square "
                            "frames a multiple of 16 on a side (convert with --image-size 64)", cfg.dataset)
    model = online_gan = None
    if cfg.uses_model:
        model = WorldModel.load(cfg.world_model)
        if model.arch.image_size != data.images.shape[1]:
            raise BadInputError(f"was trained on {model.arch.image_size}px frames, the dataset has "
                                f"{data.images.shape[1]}px", cfg.world_model)
        online_gan = OnlineGan(cfg.world_model, model) if cfg.gan_updates > 0 and model.kind == "gan" else None
    return data, model, online_gan


def open_run(cfg: MghConfig, data: Transitions, overwrite: bool, resume: bool) -> Run:
    """A fresh run folder with the inputs' provenance, or the one to resume: same settings (but
    :data:`RESUMABLE`) and the same dataset."""
    budget = "offline_rounds" if cfg.offline else "real_samples"
    if not resume:
        facts: dict = {"dataset_transitions": len(data)}
        if cfg.uses_model:
            facts["world_model_fidelity"] = _fidelity(cfg.world_model)
        return Run(cfg, overwrite=overwrite, provenance=facts, budget=budget,
                   inputs={"dataset": cfg.dataset, "world_model": cfg.world_model if cfg.uses_model else None})
    run = Run(cfg, resume=True, budget=budget,
              inputs={"dataset": cfg.dataset, "world_model": cfg.world_model if cfg.uses_model else None})
    saved = yaml.safe_load((run.path / "config.yaml").read_text()) or {}
    provenance, settings = saved.pop("provenance", {}), config_dict(cfg)
    changed = sorted(k for k, v in settings.items() if k not in RESUMABLE and saved.get(k) != v)
    if changed:
        run.close()
        raise BadInputError(f"cannot be resumed with other settings ({', '.join(changed)}); only "
                            f"{', '.join(RESUMABLE)} may change", run.path)
    if input_hash(cfg.dataset) != provenance.get("dataset_hash"):
        run.close()
        raise BadInputError("is not the dataset the run was started on (its content hash differs)", cfg.dataset)
    return run


def initialise(cfg: MghConfig, data: Transitions, model: WorldModel | None, online_gan: OnlineGan | None,
               rng: np.random.Generator, started: float) -> MghState:
    """Lines 1-5: actor, critic and their targets, and the replay buffer filled with the expert episodes. The
    frame encoder is fitted first (to the dataset's target labels), as the buffer holds its features."""
    normaliser = Normaliser.fit(data.states)
    encoder, encoder_loss = fit_encoder(data.images, data.achieved_goals, cfg.encoder_epochs, seed=cfg.seed,
                                        features=cfg.encoder_features)
    agent = DDPG(cfg.encoder_features + data.states.shape[1], GOAL_DIM, ACTION_DIM, cfg, seed=cfg.seed)
    policy = GoalPolicy(encoder, agent.actor_average, normaliser, cfg.hidden, {"variant": cfg.variant})
    buffer = EpisodeBuffer(success_ends_episode=True)
    features = policy.observe(data.images, data.states)
    for rows in _dataset_episodes(data):
        crashed = data.frame_dones[rows[-2]] and not data.frame_rewards[rows[-2]]  # ended, not at the target
        buffer.add_episode(features[rows], data.achieved_goals[rows], _desired(data.desired_goals[rows[0]]),
                           data.actions[rows[:-1], :ACTION_DIM], terminal=_last(len(rows) - 1, crashed), demo=True)
    return MghState(data, model, online_gan, encoder, normaliser, agent, policy, buffer, rng, encoder_loss,
                    len(data.images), len(data), started)


def pretrain(state: MghState, cfg: MghConfig) -> None:
    """Line 7: actor and critic fitted on the expert data before the first flight."""
    learn(state, cfg, cfg.pretrain_updates, cfg.pretrain_q_filter)


def fly_real_episode(state: MghState, cfg: MghConfig, env: QuadRoomEnv) -> dict:
    """Lines 9-13 and 16: one explored real episode, within the real-sample budget, into the buffer (and, with a
    world model, into the GAN's data); its row of metrics."""
    flight = fly_episode(env, state.policy, state.agent, state.rng, int(state.rng.integers(HELD_OUT_SEED)),
                         min(cfg.max_steps, cfg.real_samples - state.real))
    steps = len(flight["action"])
    state.real += steps
    state.buffer.add_episode(flight["feature"], flight["achieved"], DESIRED_GOAL, flight["action"],
                             terminal=_last(steps, flight["collision"]))
    if state.model is not None:
        reached = np.append(sparse_reward(flight["achieved"][1:], DESIRED_GOAL), 0.0)
        state.data = state.data.with_episode(
            flight["image"], flight["state"],
            _with_yaw(np.vstack([flight["action"], flight["action"][-1:]]), state.data.actions.shape[1]),
            flight["achieved"], np.tile(DESIRED_GOAL, (steps + 1, 1)), reached, reached > 0)
    return {"steps": steps, "success": float(flight["success"]), "collision": float(flight["collision"])}


def imagine(state: MghState, cfg: MghConfig) -> dict:
    """Lines 14-15: imagined rollouts of ``horizon`` steps from real frames under the explored policy, into the
    buffer as generated episodes."""
    data, model = state.data, state.model
    starts = data.index[state.rng.integers(0, len(data), cfg.model_rollouts)]

    def explore(images: np.ndarray, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return _with_yaw(state.agent.act(state.policy.observe(images, states), goals, state.rng),
                         model.arch.action_dim)

    imagined = model.imagine(data.images[starts], data.states[starts], np.tile(DESIRED_GOAL, (len(starts), 1)),
                             explore, cfg.horizon, seed=int(state.rng.integers(2**31)),
                             previous_actions=data.previous_actions(starts))
    return {"generated": add_imagined(state.buffer, state.policy, imagined)}


def update_gan(state: MghState, cfg: MghConfig) -> dict:
    """Lines 18-22: ``gan_updates`` adversarial steps of the world model on the real data (none if frozen)."""
    out: dict = {}
    for _ in range(cfg.gan_updates if state.online_gan else 0):
        losses = state.online_gan.update(state.data, state.rng.integers(0, len(state.data), cfg.gan_batch))
        out.update({f"gan_{k}": v for k, v in losses.items() if k in ("d", "g")})
        state.gan_steps += 1
    return out


def learn(state: MghState, cfg: MghConfig, count: int, q_filter: bool) -> dict:
    """Lines 23-33: ``count`` batches drawn from the buffer (HER relabels their goals as they are drawn), each
    one critic and one actor step with soft target updates; the last step's losses."""
    losses: dict = {}
    t0 = time.time()
    for _ in range(count):
        losses = state.agent.update(state.buffer.sample(cfg.batch_size, state.rng, cfg.her, reward), q_filter)
    state.update_time += time.time() - t0
    state.updates += count
    return losses


def evaluate(state: MghState, run: Run, cfg: MghConfig) -> None:
    """Fly the policy on the held-out seeds; log it, save its policy (and as the kept one if it is the best so
    far) and a trainer checkpoint to resume from."""
    result = fly_policy(state.policy, cfg.eval_episodes, HELD_OUT_SEED, cfg.max_steps, state.encoder.image_size)
    row = {"real_samples": state.real, "episode": state.episode,
           **{k: v for k, v in result.items() if k != "outcomes"}}
    state.evals.append(row)
    run.log(row, "evals")
    run.scalars(_done(state, cfg), {f"eval/{k}": row.get(k) for k in
                                    ("success_rate", "collision_rate", "timeout_rate", "time_to_target_s")})
    extra = {"real_samples": state.real, "success_rate": result["success_rate"]}
    state.policy.save(run.checkpoints / f"policy-{state.real:06d}.safetensors", extra)
    if cfg.keep_best and best_evaluation([e["success_rate"] for e in state.evals]) == len(state.evals) - 1:
        state.policy.save(run.checkpoints / KEPT_POLICY, extra)
        state.kept_at = state.real
    run.save_trainer(trainer_state(state))


def log_episode(state: MghState, run: Run, cfg: MghConfig, row: dict) -> None:
    """One row of metrics.jsonl and its TensorBoard scalars."""
    run.log({**row, "real_samples": state.real, "buffer": len(state.buffer),
             "buffer_generated": state.buffer.generated, "time_s": round(time.time() - state.started, 2)})
    run.scalars(_done(state, cfg), {
        **{f"losses/{k}": row.get(k) for k in ("critic_loss", "actor_loss", "gan_d", "gan_g")},
        **{f"charts/{k}": row.get(k) for k in ("success", "collision", "steps")},
        "charts/buffer_generated": state.buffer.generated})


def summarise(state: MghState, cfg: MghConfig, interrupted: bool) -> dict:
    """summary.json: the run's headline figures."""
    curve = ([e["real_samples"] for e in state.evals], [e["success_rate"] for e in state.evals])
    return {"variant": cfg.variant, "real_samples": state.real, "episodes": state.episode,
            "dataset_transitions": state.dataset_transitions, "generated_transitions": state.buffer.generated,
            "her_relabelled": state.buffer.relabelled, "gan_updates": state.gan_steps,
            "gradient_updates": state.updates, "updates_per_s": round(state.updates / max(state.update_time, 1e-9), 1),
            "wall_time_s": round(time.time() - state.started, 1), "encoder_loss": state.encoder_loss,
            "final": state.evals[-1] if state.evals else None, "kept_policy": state.kept_at,
            "convergence": convergence(*curve, threshold=cfg.success_threshold), "interrupted": interrupted}


def _done(state: MghState, cfg: MghConfig) -> int:
    """Progress through the budget: real samples flown (``offline``: rounds)."""
    return state.episode if cfg.offline else state.real


# --- trainer checkpoint (--resume) ---------------------------------------------------------------------------


_PAIR_FIELDS = ("index", "next_index")
"""Transitions' per-transition arrays; its other arrays are per frame."""


def trainer_state(state: MghState) -> dict:
    """What ``--resume`` needs to go on exactly where this evaluation left off, as tensors and plain values
    (``weights_only`` loads it): networks, optimisers, buffer, the real flights added to the GAN's data, the
    GAN, random generators, counters and the evaluations so far."""
    gan = state.online_gan
    flights = None
    if state.model is not None:
        flights = {f.name: torch.from_numpy(np.ascontiguousarray(getattr(state.data, f.name)[
            state.dataset_transitions if f.name in _PAIR_FIELDS else state.dataset_frames:]))
            for f in fields(Transitions)}
    return {
        "format_version": TRAINER_FORMAT,
        "agent": state.agent.state_dict(),
        "encoder": state.encoder.state_dict(), "encoder_loss": list(state.encoder_loss),
        "normaliser": {"mean": torch.from_numpy(state.normaliser.mean), "std": torch.from_numpy(state.normaliser.std)},
        "buffer": state.buffer.state_dict(),
        "flights": flights,
        "gan": None if gan is None else {"generator": gan.model.generator.state_dict(),
                                         "discriminator": gan.D.state_dict(),
                                         "opt_g": gan.opt_g.state_dict(), "opt_d": gan.opt_d.state_dict()},
        "rng": state.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
        "counters": {"real": state.real, "episode": state.episode, "next_eval": state.next_eval,
                     "gan_steps": state.gan_steps, "updates": state.updates, "update_time": state.update_time,
                     "kept_at": state.kept_at, "elapsed": time.time() - state.started},
        "evals": list(state.evals),
    }


def restore(cfg: MghConfig, run: Run, data: Transitions, model: WorldModel | None, online_gan: OnlineGan | None,
            rng: np.random.Generator) -> MghState:
    """The state :func:`trainer_state` saved in ``run``; the rows logged after it (a run stopped between
    evaluations) are dropped, as those episodes are flown again."""
    saved = run.load_trainer(torch_device(cfg.device))
    try:
        if saved.get("format_version") != TRAINER_FORMAT:
            raise ValueError(f"format {saved.get('format_version')}, this version reads {TRAINER_FORMAT}")
        encoder = FrameEncoder(data.images.shape[1], cfg.encoder_features)
        encoder.load_state_dict(saved["encoder"])
        normaliser = Normaliser(saved["normaliser"]["mean"].numpy(), saved["normaliser"]["std"].numpy())
        agent = DDPG(cfg.encoder_features + data.states.shape[1], GOAL_DIM, ACTION_DIM, cfg, seed=cfg.seed)
        agent.load_state_dict(saved["agent"])
        policy = GoalPolicy(encoder, agent.actor_average, normaliser, cfg.hidden, {"variant": cfg.variant})
        buffer = EpisodeBuffer(success_ends_episode=True)
        buffer.load_state_dict(saved["buffer"])
        state = MghState(data, model, online_gan, encoder, normaliser, agent, policy, buffer, rng,
                         list(saved["encoder_loss"]), len(data.images), len(data), 0.0,
                         evals=list(saved["evals"]))
        if model is not None and saved["flights"] is not None:
            flights = saved["flights"]
            state.data = Transitions(**{f.name: np.concatenate([getattr(data, f.name), flights[f.name].numpy()])
                                        for f in fields(Transitions)})
        if online_gan is not None and saved["gan"] is not None:
            model.generator.load_state_dict(saved["gan"]["generator"])
            online_gan.D.load_state_dict(saved["gan"]["discriminator"])
            online_gan.opt_g.load_state_dict(saved["gan"]["opt_g"])
            online_gan.opt_d.load_state_dict(saved["gan"]["opt_d"])
        counters = saved["counters"]
        for name in ("real", "episode", "next_eval", "gan_steps", "updates", "update_time", "kept_at"):
            setattr(state, name, counters[name])
        state.started = time.time() - counters["elapsed"]
        rng.bit_generator.state = saved["rng"]
        torch.set_rng_state(saved["torch_rng"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        run.close()
        raise BadInputError(f"cannot be resumed: its trainer checkpoint does not fit these settings "
                            f"({(str(exc).splitlines() or [type(exc).__name__])[0][:160]})", run.trainer_path) from None
    run.rewind("episode", state.episode, ("metrics", "evals"), step=state.real + 1)
    return state


# --- the loop's parts ----------------------------------------------------------------------------------------


def _dataset_episodes(data: Transitions) -> list[np.ndarray]:
    """Frame rows of each dataset episode, in order."""
    change = np.flatnonzero(np.diff(data.episode_index)) + 1
    return [rows for rows in np.split(np.arange(len(data.images)), change) if len(rows) > 1]


def _desired(goals: np.ndarray) -> np.ndarray:
    """A dataset's desired goal, or the task's where the dataset has none."""
    return goals if goals[0] > 0.5 else DESIRED_GOAL


def _last(steps: int, flag: bool) -> np.ndarray:
    """Per-transition terminal flags: only the last one, and only if ``flag``."""
    terminal = np.zeros(steps, np.float32)
    terminal[-1] = float(flag)
    return terminal


def _with_yaw(actions: np.ndarray, width: int) -> np.ndarray:
    return np.pad(actions, ((0, 0), (0, width - actions.shape[1])))


def fly_episode(env: QuadRoomEnv, policy: GoalPolicy, agent: DDPG, rng: np.random.Generator, seed: int,
                max_steps: int) -> dict[str, np.ndarray]:
    """One explored real episode of at most ``max_steps``; frames, states, goals, actions and outcome."""
    obs, _ = env.reset(seed=seed)
    frames = {"image": [obs["observation"]["image"]], "state": [obs["observation"]["state"]],
              "achieved": [obs["achieved_goal"]], "feature": []}
    actions, info, done = [], {"is_success": False, "collision": False}, False
    while not done and len(actions) < max_steps:
        x = policy.observe(obs["observation"]["image"][None], obs["observation"]["state"][None])[0]
        frames["feature"].append(x)
        action = agent.act(x, obs["desired_goal"], rng)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        actions.append(action)
        frames["image"].append(obs["observation"]["image"])
        frames["state"].append(obs["observation"]["state"])
        frames["achieved"].append(obs["achieved_goal"])
    frames["feature"].append(policy.observe(obs["observation"]["image"][None], obs["observation"]["state"][None])[0])
    out = {k: np.stack(v) for k, v in frames.items()}
    out["action"] = np.stack(actions).astype(np.float32)
    out["success"], out["collision"] = bool(info["is_success"]), bool(info["collision"])
    return out


def add_imagined(buffer: EpisodeBuffer, policy: GoalPolicy, imagined: dict[str, np.ndarray]) -> int:
    """Imagined rollouts (``WorldModel.imagine``) into the buffer as generated episodes; returns transitions."""
    first = policy.observe(imagined["image"], imagined["state"])
    after = policy.observe(imagined["next_image"], imagined["next_state"])
    for r in np.unique(imagined["rollout"]):
        m = np.flatnonzero(imagined["rollout"] == r)
        buffer.add_episode(np.concatenate([first[m[:1]], after[m]]),
                           np.concatenate([imagined["achieved_goal"][m[:1]], imagined["next_achieved_goal"][m]]),
                           imagined["desired_goal"][m[0]], imagined["action"][m, :ACTION_DIM], generated=True)
    return len(imagined["rollout"])


def _fidelity(world_model: str | None) -> dict | None:
    """The world model's own held-out figures, printed so a user sees what quality of data is mixed in."""
    path = Path(str(world_model)) / "fidelity.json"
    if not path.exists():
        return None
    figures = json.loads(path.read_text())
    error = figures.get("homography", {}).get("error_mean")
    if error is not None:
        print(f"world model {world_model}: homography error {error:.3f} on held-out episodes"
              + (" — worse than 0.5, its transitions may mislead the learner" if error > 0.5 else ""),
              file=sys.stderr)
    return figures
