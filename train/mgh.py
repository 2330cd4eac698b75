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

Algorithm 2 as run here: the replay buffer starts with the expert dataset
(line 5); the world model is a pre-trained ``train gan`` run (line 6) and the
frame encoder, then the actor-critic, are fitted on the dataset (line 7; the
actor's behaviour-cloning term clones every expert action, then and after,
see ``q_filter``). Each
episode the policy flies one real episode in the QuadRoom simulator with
exploration noise, within a budget of real samples (lines 9-13); the world
model adds imagined rollouts of ``horizon`` steps from real frames under the
same explored policy (lines 14-15, Algorithm 2's one-step prediction is
``horizon=1``); the GAN takes ``gan_updates`` adversarial steps on the real
data (18-22); HER relabels goals when batches are drawn (23-27, the replay
keeps whole episodes, real and imagined); then ``updates_per_episode`` critic
and actor steps with soft target updates (28-33). ``--offline`` skips the real
flights and learns from the dataset and the model alone.

Every real sample is counted (``real_samples``, the x-axis of every curve: the
real transitions flown during training, not the dataset's). The policy is
evaluated every ``eval_every`` real samples on held-out seeds.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.lerobot.transitions import Transitions, load_transitions
from mghdata.outputs import check_output, remove_path
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.evaluation import HELD_OUT_SEED, fly_policy
from mghdata.quadroom.target import DESIRED_GOAL, sparse_reward
from train.curves import best_evaluation, convergence
from train.ddpg import DDPG, DDPGConfig, EpisodeBuffer
from train.gan import OnlineGan
from train.goal_policy import ACTION_DIM, GOAL_DIM, GoalPolicy, fit_encoder
from train.her import HerConfig
from train.progress import episode_progress
from train.provenance import dataset_hash, git_revision
from train.world_model import Normaliser, WorldModel

VARIANTS = {"ddpg": (False, False), "ddpg-her": (True, False), "ddpg-gan": (False, True), "mgh": (True, True)}
"""variant -> (HER, world-model transitions)."""


@dataclass(frozen=True, kw_only=True)
class MghConfig(DDPGConfig):
    """The DDPG settings (inherited) and the MGH loop's; one set for every variant."""

    dataset: str
    """LeRobot dataset of expert QuadRoom flights: the replay buffer's start."""
    output: str
    variant: str = "mgh"
    world_model: str | None = None
    """A ``train gan`` run folder (needed by ddpg-gan and mgh)."""
    real_samples: int = 10_000
    """Budget of real transitions flown while training."""
    offline: bool = False
    """Fly nothing: learn from the dataset (and the model) for ``offline_rounds`` rounds."""
    offline_rounds: int = 100
    max_steps: int = 100
    """Episode time limit, in control ticks (20 s at 5 Hz)."""
    her_strategy: str = "future"
    her_k: int = 4
    updates_per_episode: int = 40
    pretrain_updates: int = 1000
    """Actor-critic updates on the dataset before the first flight (Algorithm 2 line 7)."""
    pretrain_q_filter: bool = False
    """Q-filter the behaviour cloning while pre-training too. By default pre-training clones every expert
    action: the critic is still untrained then, and its verdicts left the pre-trained policy at 0-20 %
    success on held-out seeds (3 seeds, 8K expert samples) where plain cloning gives 96-100 %."""
    encoder_epochs: int = 8
    encoder_features: int = 64
    model_rollouts: int = 32
    """Imagined rollouts per episode (ddpg-gan, mgh)."""
    horizon: int = 3
    gan_updates: int = 1
    """Adversarial steps of the world model on real data per episode (lines 18-22); 0 freezes it."""
    gan_batch: int = 64
    eval_every: int = 1000
    """Real samples between closed-loop evaluations (``offline``: rounds)."""
    eval_episodes: int = 20
    success_threshold: float = 0.9
    """Success rate that counts as converged (see ``train.curves.convergence``)."""
    keep_best: bool = True
    """The run's policy is its best evaluation (the latest of equals), as Stable-Baselines3's EvalCallback
    keeps a best model: the curves oscillate, and the last checkpoint may be a trough. False keeps the last."""
    q_filter: bool = False
    """Q-filter the behaviour cloning after pre-training (Nair et al.'s protocol). By default every expert
    action is cloned throughout: with the filter, fine-tuning lost and regained the cloned policy's success
    (troughs of 0-15 % from 100 % at 8K expert samples) and ended lower at 2K (kept policies 46-80 % on
    test seeds against 84-96 % unfiltered; 3 seeds each)."""
    bc_weight: float = 2.0
    """Behaviour cloning of the expert rows (Nair et al. 2018): keeps the actor near the demonstrations
    while the critic's gradient improves on them; 0 is the paper's plain DDPG."""
    actor_lr: float = 1e-4
    """DDPG's (Lillicrap et al.) actor rate: at the HER paper's 1e-3 the policy reached and then lost
    100 % success within 6K real samples here."""
    tau: float = 0.01
    policy_average: float = 0.0
    """Evaluate and keep an average of the actor's recent weights (``DDPG.actor_average``, at this rate) rather
    than its latest; flights still use the latest. 0.002 (about the last 500 updates, one evaluation interval)
    smoothed the dips between evaluations in the runs measured (README, Benchmarks, "averaged actor"); off by
    default until the study is rerun with it."""
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise BadArgumentError(f"--variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if VARIANTS[self.variant][1] and not self.world_model:
            raise BadArgumentError(f"--variant {self.variant} uses world-model transitions: give --world-model RUN")
        if self.real_samples < 0 or self.horizon < 1 or self.eval_every < 1 or self.eval_episodes < 1:
            raise BadArgumentError("--real-samples must be >= 0; horizon, eval-every and eval-episodes >= 1")
        HerConfig(self.her_strategy, self.her_k)  # validates

    @property
    def her(self) -> HerConfig | None:
        return HerConfig(self.her_strategy, self.her_k) if VARIANTS[self.variant][0] else None

    @property
    def uses_model(self) -> bool:
        return VARIANTS[self.variant][1]


def reward(achieved: np.ndarray, desired: np.ndarray, info: dict) -> np.ndarray:
    return sparse_reward(achieved, desired)


class _Run:
    """The run folder: config.yaml, metrics.jsonl (one row per episode), evals.jsonl, checkpoints, summary."""

    def __init__(self, cfg: MghConfig, overwrite: bool) -> None:
        self.path = check_output(cfg.output, overwrite)
        remove_path(self.path)
        (self.path / "checkpoints").mkdir(parents=True)
        from torch.utils.tensorboard import SummaryWriter

        self.tensorboard = SummaryWriter(str(self.path / "tensorboard"))
        self.metrics = (self.path / "metrics.jsonl").open("a")
        self.evals: list[dict] = []
        self.started = time.time()

    def log(self, row: dict) -> None:
        self.metrics.write(json.dumps(row) + "\n")
        self.metrics.flush()
        for key in ("critic_loss", "actor_loss", "success"):
            if key in row:
                self.tensorboard.add_scalar(f"train/{key}", row[key], row["real_samples"])

    def log_eval(self, row: dict) -> None:
        self.evals.append(row)
        with (self.path / "evals.jsonl").open("a") as f:
            f.write(json.dumps(row) + "\n")
        for key in ("success_rate", "collision_rate"):
            self.tensorboard.add_scalar(f"eval/{key}", row[key], row["real_samples"])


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


def train(cfg: MghConfig, overwrite: bool = False, progress: bool = True) -> Path:
    """Train one variant into ``cfg.output``; returns the run folder."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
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
    run = _Run(cfg, overwrite)
    provenance = {"dataset_hash": dataset_hash(cfg.dataset), "git_revision": git_revision(),
                  "dataset_transitions": len(data)}
    if cfg.uses_model:
        provenance["world_model_fidelity"] = _fidelity(cfg.world_model)
    (run.path / "config.yaml").write_text(yaml.safe_dump(
        {**asdict(cfg), "hidden": list(cfg.hidden), "provenance": provenance}, sort_keys=False))

    # Lines 5 and 7: the buffer starts with the expert data; encoder and actor-critic fit on it.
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
    update_time, updates = 0.0, 0

    def learn(count: int, row: dict, q_filter: bool) -> None:
        """``count`` critic and actor updates on batches of the buffer (lines 23-33)."""
        nonlocal update_time, updates
        t0 = time.time()
        for _ in range(count):
            row.update(agent.update(buffer.sample(cfg.batch_size, rng, cfg.her, reward), q_filter))
        update_time += time.time() - t0
        updates += count

    def imagine() -> dict:
        """Imagined rollouts from real frames under the explored policy (lines 14-15), then the GAN's
        adversarial steps on the real data (18-22)."""
        nonlocal gan_steps
        starts = data.index[rng.integers(0, len(data), cfg.model_rollouts)]

        def explore(images, states, goals):
            return _with_yaw(agent.act(policy.observe(images, states), goals, rng), model.arch.action_dim)

        imagined = model.imagine(data.images[starts], data.states[starts], np.tile(DESIRED_GOAL, (len(starts), 1)),
                                 explore, cfg.horizon, seed=int(rng.integers(2**31)),
                                 previous_actions=data.previous_actions(starts))
        out = {"generated": add_imagined(buffer, policy, imagined)}
        for _ in range(cfg.gan_updates if online_gan else 0):
            out.update({f"gan_{k}": v for k, v in online_gan.update(
                data, rng.integers(0, len(data), cfg.gan_batch)).items() if k in ("d", "g")})
            gan_steps += 1
        return out

    gan_steps = 0
    learn(cfg.pretrain_updates, {}, cfg.pretrain_q_filter)

    env = QuadRoomEnv(image_size=encoder.image_size, max_steps=cfg.max_steps)
    real, episode, next_eval, interrupted = 0, 0, 0, False
    total = cfg.offline_rounds if cfg.offline else cfg.real_samples

    kept, kept_at = run.path / "checkpoints" / "policy.safetensors", None

    def evaluate() -> None:
        nonlocal kept_at
        result = fly_policy(policy, cfg.eval_episodes, HELD_OUT_SEED, cfg.max_steps, encoder.image_size)
        run.log_eval({"real_samples": real, "episode": episode, **{k: v for k, v in result.items()
                                                                   if k != "outcomes"}})
        extra = {"real_samples": real, "success_rate": result["success_rate"]}
        policy.save(run.path / "checkpoints" / f"policy-{real:06d}.safetensors", extra)
        if cfg.keep_best and best_evaluation([e["success_rate"] for e in run.evals]) == len(run.evals) - 1:
            policy.save(kept, extra)
            kept_at = real

    try:
        evaluate()
        next_eval = cfg.eval_every
        with episode_progress(total, f"training {cfg.variant}", progress) as advance:
            while (episode < cfg.offline_rounds) if cfg.offline else (real < cfg.real_samples):
                row: dict = {"episode": episode + 1}
                if not cfg.offline:
                    flight = fly_episode(env, policy, agent, rng, int(rng.integers(HELD_OUT_SEED)),
                                         min(cfg.max_steps, cfg.real_samples - real))
                    steps = len(flight["action"])
                    real += steps
                    buffer.add_episode(flight["feature"], flight["achieved"], DESIRED_GOAL, flight["action"],
                                       terminal=_last(steps, flight["collision"]))
                    if model is not None:
                        reached = np.append(sparse_reward(flight["achieved"][1:], DESIRED_GOAL), 0.0)
                        data = data.with_episode(flight["image"], flight["state"],
                                                 _with_yaw(np.vstack([flight["action"], flight["action"][-1:]]),
                                                           data.actions.shape[1]),
                                                 flight["achieved"], np.tile(DESIRED_GOAL, (steps + 1, 1)),
                                                 reached, reached > 0)
                    row.update(steps=steps, success=float(flight["success"]), collision=float(flight["collision"]))
                    advance(steps)
                else:
                    advance(1)
                if model is not None:
                    row.update(imagine())
                learn(cfg.updates_per_episode, row, cfg.q_filter)
                episode += 1
                run.log({**row, "real_samples": real, "buffer": len(buffer), "buffer_generated": buffer.generated,
                         "time_s": round(time.time() - run.started, 2)})
                if (episode if cfg.offline else real) >= next_eval:
                    evaluate()
                    next_eval += cfg.eval_every
        if not run.evals or run.evals[-1]["episode"] != episode:
            evaluate()
    except KeyboardInterrupt:
        interrupted = True
    if not cfg.keep_best or kept_at is None:
        policy.save(kept, {"real_samples": real})
        kept_at = real
    curve = ([e["real_samples"] for e in run.evals], [e["success_rate"] for e in run.evals])
    summary = {"variant": cfg.variant, "real_samples": real, "episodes": episode, "dataset_transitions":
               provenance["dataset_transitions"], "generated_transitions": buffer.generated,
               "her_relabelled": buffer.relabelled, "gan_updates": gan_steps,
               "gradient_updates": updates, "updates_per_s": round(updates / max(update_time, 1e-9), 1),
               "wall_time_s": round(time.time() - run.started, 1), "encoder_loss": encoder_loss,
               "final": run.evals[-1] if run.evals else None,
               "kept_policy": kept_at,
               "convergence": convergence(*curve, threshold=cfg.success_threshold), "interrupted": interrupted}
    (run.path / "summary.json").write_text(json.dumps(summary, indent=2))
    run.metrics.close()
    run.tensorboard.close()
    if interrupted:
        raise KeyboardInterrupt
    return run.path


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
