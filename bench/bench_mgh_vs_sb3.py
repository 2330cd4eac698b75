"""MGH vs Stable-Baselines3 DDPG+HER: real samples and wall-clock time to 90 % success on held-out QuadRoom seeds.

Both learners start from the same expert dataset in their replay buffer, fly the same budget of real QuadRoom
samples and are evaluated at the same points (every ``--eval-every`` real samples, at the first episode end past
each mark, after that episode's updates) on the same held-out seeds with ``mghdata.quadroom.evaluation.fly_policy``
(deterministic policy, ``--eval-episodes`` episodes from ``HELD_OUT_SEED``). For each the table gives the real
samples at which the curve first reached 90 % and at which it converged (``train.curves.convergence``: at or above
90 % and never below 80 % after), the final success rate, wall-clock seconds (total and to convergence), gradient
updates and updates per second of update time.

* MGH: ``train.mgh.train`` with ``variant="mgh"`` (GAN world model ``--world-model``, HER future/4, frozen frame
  encoder fitted on the dataset, BC on every expert action: ``MghConfig``'s defaults), or a finished run folder
  given with ``--skip-mgh``. Its time is its own clock (``summary.json``'s ``wall_time_s``, which starts after
  the dataset is loaded); the time of each evaluation is read from the checkpoint ``train`` saves right after it.
* SB3: ``stable_baselines3.DDPG`` with ``MultiInputPolicy`` and ``HerReplayBuffer`` (``future``,
  ``n_sampled_goal=4``) on ``FlatQuadRoom``, a wrapper of ``QuadRoomEnv`` whose observation is a flat Dict:
  ``observation`` the 64x64x3 uint8 image, ``state`` the 6-d IMU state, ``achieved_goal`` and ``desired_goal``.
  SB3's HER needs the three goal-convention keys at the top level and cannot take a nested Dict, so the image is
  ``observation`` and the state rides as an extra key (``CombinedExtractor`` encodes every key: NatureCNN on the
  image, flatten on the vectors). The extractor here (``GoalBlindExtractor``) drops ``achieved_goal``, which SB3
  would otherwise feed to actor and critic: it is the exact target projection, which MGH's policy does not get
  (it sees image, state and desired goal) and which ``fly_policy`` does not pass. The CNNs are trained end to end
  (separate actor and critic CNNs, SB3's default); the state is not normalised.

  Matched to the MGH run's config: the dataset's episodes are added to the replay buffer first, transition by
  transition through ``replay_buffer.add`` (actions ``[:, :3]``, reward from the achieved goal, ``done`` at each
  episode's end, ``TimeLimit.truncated`` where it ended by the time limit rather than success or collision);
  then ``pretrain_updates`` gradient steps on them (as MGH's Algorithm 2 line 7), then ``learn`` for
  ``real_samples`` env steps with ``learning_starts=0``, ``train_freq=(1, "episode")`` and
  ``gradient_steps=updates_per_episode`` (40): the same schedule as MGH's loop, 40 updates after each real
  episode (about 0.5 per real step at ~85 steps an episode). Same batch size (256), gamma, tau, learning rate
  (SB3 has one for actor and critic; MGH's are equal), hidden layers (256, 256), Gaussian exploration noise
  (std 0.2), episode limit, seed, and a last episode cut at the budget. Not matched (SB3 has no such
  options): MGH's 20 % uniformly random actions, its action L2 penalty and its BC term. Training seeds are
  drawn below ``HELD_OUT_SEED``, as MGH does. SB3's wall clock starts after the dataset is loaded and counts
  the buffer fill, pretraining, flights, updates and evaluations.

``--quick`` is a smoke run (under two minutes): 200 real samples, evaluations every 100 on 2 episodes, 20
pretraining updates, 5 updates per episode, 1 encoder epoch and 4 imagined rollouts per episode; it overrides the
budget flags. Torch runs on ``--threads`` threads (1 by default, for a shared machine) on both sides.

Usage: python bench/bench_mgh_vs_sb3.py [--quick] [--skip-mgh RUN] [--real-samples 10000] [--out FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from mghdata.lerobot.transitions import load_transitions
from mghdata.quadroom.env import QuadRoomEnv
from mghdata.quadroom.evaluation import HELD_OUT_SEED, fly_policy
from mghdata.quadroom.target import sparse_reward
from train.curves import convergence
from train.goal_policy import ACTION_DIM
from train.mgh import MghConfig, _dataset_episodes, _desired

WORK = "/tmp/rq3/reports/rq3/work"
QUICK = {"real_samples": 200, "eval_every": 100, "eval_episodes": 2, "pretrain_updates": 20, "encoder_epochs": 1,
         "model_rollouts": 4, "updates_per_episode": 5}
"""``--quick``'s budget. 5 updates an episode, not 40: the barely pretrained policies crash within ~10 steps, so 40
would be ~5 updates per real step, and SB3's end-to-end CNN updates cost ~0.25 s each on one shared core."""


def mgh_config(args: argparse.Namespace, output: str) -> MghConfig:
    budget = {"real_samples": args.real_samples, "eval_every": args.eval_every, "eval_episodes": args.eval_episodes}
    return MghConfig(dataset=args.dataset, output=output, variant="mgh", world_model=args.world_model,
                     seed=args.seed, threads=args.threads, **(QUICK if args.quick else budget))


def read_config(run: Path) -> MghConfig:
    raw = yaml.safe_load((run / "config.yaml").read_text())
    fields = {f.name for f in dataclasses.fields(MghConfig)}
    values = {k: v for k, v in raw.items() if k in fields}
    values["hidden"] = tuple(values.get("hidden", (256, 256)))
    return MghConfig(**values)


def mgh_result(run: Path) -> dict:
    """The MGH run's curve, with the seconds from its start to the end of each evaluation."""
    summary = json.loads((run / "summary.json").read_text())
    evals = [json.loads(line) for line in (run / "evals.jsonl").read_text().splitlines() if line.strip()]
    start = (run / "config.yaml").stat().st_mtime
    offset = summary["wall_time_s"] - ((run / "summary.json").stat().st_mtime - start)  # run start -> config
    for row in evals:
        ckpt = run / "checkpoints" / f"policy-{row['real_samples']:06d}.safetensors"
        row["time_s"] = round(ckpt.stat().st_mtime - start + offset, 2) if ckpt.exists() else None
    return {"curve": [{"real_samples": e["real_samples"], "success_rate": e["success_rate"],
                       "collision_rate": e["collision_rate"], "time_s": e["time_s"]} for e in evals],
            "wall_s": summary["wall_time_s"], "gradient_updates": summary["gradient_updates"],
            "updates_per_s": summary["updates_per_s"], "real_samples_flown": summary["real_samples"],
            "episodes": summary["episodes"], "run": str(run)}


def sb3_side(cfg: MghConfig) -> dict:
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.torch_layers import CombinedExtractor

    class FlatQuadRoom(gym.Env):
        """QuadRoomEnv with a flat Dict observation (SB3's HER layout); the episode is cut at ``budget`` steps."""

        def __init__(self, max_steps: int, budget: int, image_size: int = 64) -> None:
            self.env = QuadRoomEnv(image_size=image_size, max_steps=max_steps)
            inner = self.env.observation_space
            self.observation_space = spaces.Dict({
                "observation": inner["observation"]["image"], "state": inner["observation"]["state"],
                "achieved_goal": inner["achieved_goal"], "desired_goal": inner["desired_goal"]})
            self.action_space = self.env.action_space
            self.budget, self.steps, self.seeds = budget, 0, np.random.default_rng(0)

        @staticmethod
        def flat(obs: dict) -> dict:
            return {"observation": obs["observation"]["image"], "state": obs["observation"]["state"],
                    "achieved_goal": obs["achieved_goal"], "desired_goal": obs["desired_goal"]}

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.seeds = np.random.default_rng(seed)
            obs, info = self.env.reset(seed=int(self.seeds.integers(HELD_OUT_SEED)))  # training seeds only
            return self.flat(obs), info

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.steps += 1
            return self.flat(obs), reward, terminated, truncated or self.steps >= self.budget, info

        def compute_reward(self, achieved_goal, desired_goal, info):
            return self.env.compute_reward(achieved_goal, desired_goal, info)

    class GoalBlindExtractor(CombinedExtractor):
        """SB3's CombinedExtractor on every key but ``achieved_goal`` (MGH's policy does not see it either)."""

        def __init__(self, observation_space: spaces.Dict, **kwargs) -> None:
            super().__init__(spaces.Dict({k: v for k, v in observation_space.spaces.items()
                                          if k != "achieved_goal"}), **kwargs)

    started = time.time()
    data = load_transitions(cfg.dataset)
    load_s = time.time() - started
    started = time.time()
    episodes = _dataset_episodes(data)
    env = FlatQuadRoom(cfg.max_steps, cfg.real_samples, data.images.shape[1])
    noise = NormalActionNoise(np.zeros(ACTION_DIM), cfg.exploration_noise * np.ones(ACTION_DIM))
    model = DDPG("MultiInputPolicy", env, learning_rate=cfg.actor_lr,
                 buffer_size=len(data) + cfg.real_samples + cfg.max_steps + 10, learning_starts=0,
                 batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=(1, "episode"),
                 gradient_steps=cfg.updates_per_episode, action_noise=noise, replay_buffer_class=HerReplayBuffer,
                 replay_buffer_kwargs={"n_sampled_goal": cfg.her_k, "goal_selection_strategy": cfg.her_strategy},
                 policy_kwargs={"net_arch": list(cfg.hidden), "features_extractor_class": GoalBlindExtractor},
                 seed=cfg.seed, device="cpu", verbose=0)
    model.set_logger(Logger(None, []))
    update = {"s": 0.0, "n": 0}
    sb3_train = model.train

    def timed_train(gradient_steps: int, batch_size: int = 100) -> None:
        t0 = time.time()
        sb3_train(gradient_steps=gradient_steps, batch_size=batch_size)
        update["s"] += time.time() - t0
        update["n"] += gradient_steps

    model.train = timed_train

    # The expert episodes into the buffer, as SB3 stores its own: channel-first images, one env, done at the end.
    transpose = model.env.transpose_observations
    for rows in episodes:
        goal = _desired(data.desired_goals[rows[0]])
        terminated = bool(data.frame_dones[rows[-2]])  # success or collision; else the time limit cut it
        frames = [transpose({"observation": data.images[i][None], "state": data.states[i][None],
                             "achieved_goal": data.achieved_goals[i][None], "desired_goal": goal[None]})
                  for i in rows]
        for k in range(len(rows) - 1):
            last = k == len(rows) - 2
            model.replay_buffer.add(frames[k], frames[k + 1], data.actions[rows[k], :ACTION_DIM][None],
                                    np.atleast_1d(sparse_reward(data.achieved_goals[rows[k + 1]], goal)),
                                    np.array([last]), [{"TimeLimit.truncated": last and not terminated}])
    filled = model.replay_buffer.size()
    if cfg.pretrain_updates:
        model.train(gradient_steps=cfg.pretrain_updates, batch_size=cfg.batch_size)

    def act(images: np.ndarray, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        obs = {"observation": images.transpose(0, 3, 1, 2), "state": states.astype(np.float32),
               "achieved_goal": np.zeros_like(goals, np.float32), "desired_goal": goals.astype(np.float32)}
        return model.predict(obs, deterministic=True)[0]

    curve: list[dict] = []

    def evaluate(real: int) -> None:
        result = fly_policy(act, cfg.eval_episodes, HELD_OUT_SEED, cfg.max_steps, data.images.shape[1])
        curve.append({"real_samples": real, "success_rate": result["success_rate"],
                      "collision_rate": result["collision_rate"], "time_s": round(time.time() - started, 2)})
        print(f"sb3: {real} real samples, success {result['success_rate']:.2f}, "
              f"{curve[-1]['time_s']:.0f} s, {update['n']} updates", flush=True)

    class Evaluate(BaseCallback):
        """Evaluates at the start of each rollout (after the last episode's updates) once past the next mark."""

        def __init__(self) -> None:
            super().__init__()
            self.next_eval = cfg.eval_every

        def _on_rollout_start(self) -> None:
            if self.model.num_timesteps >= self.next_eval:
                evaluate(self.model.num_timesteps)
                self.next_eval += cfg.eval_every

        def _on_step(self) -> bool:
            return True

    evaluate(0)
    model.learn(cfg.real_samples, callback=Evaluate())
    if curve[-1]["real_samples"] != model.num_timesteps:
        evaluate(model.num_timesteps)
    return {"curve": curve, "wall_s": round(time.time() - started, 1), "gradient_updates": update["n"],
            "updates_per_s": round(update["n"] / max(update["s"], 1e-9), 1),
            "real_samples_flown": int(model.num_timesteps), "episodes": int(model._episode_num),
            "dataset_transitions": filled, "dataset_load_s": round(load_s, 1)}


def headline(name: str, side: dict, threshold: float) -> dict:
    samples = [e["real_samples"] for e in side["curve"]]
    success = [e["success_rate"] for e in side["curve"]]
    conv = convergence(samples, success, threshold=threshold)
    times = {e["real_samples"]: e["time_s"] for e in side["curve"]}
    side["convergence"] = conv
    return {"method": name, "real_to_90": conv["samples_to_threshold"],
            "real_to_converge": conv["samples_to_convergence"], "final_success": success[-1],
            "wall_s": side["wall_s"], "wall_s_to_90": times.get(conv["samples_to_threshold"]),
            "wall_s_to_converge": times.get(conv["samples_to_convergence"]),
            "updates": side["gradient_updates"], "updates_per_s": side["updates_per_s"]}


def table(rows: list[dict]) -> None:
    def fmt(value: object) -> str:
        return "-" if value is None else f"{value:,.2f}" if isinstance(value, float) else str(value)

    keys = list(rows[0])
    widths = [max(len(k), *(len(fmt(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    for row in rows:
        print("  ".join(fmt(row[k]).ljust(w) for k, w in zip(keys, widths)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", default=f"{WORK}/data-10000", help="64x64 QuadRoom LeRobot dataset (expert)")
    parser.add_argument("--world-model", default=f"{WORK}/gan-10000", help="a `train gan` run folder (MGH)")
    parser.add_argument("--real-samples", type=int, default=10_000)
    parser.add_argument("--eval-every", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads, both sides (MGH's default is 2)")
    parser.add_argument("--out", default="bench/results/mgh_vs_sb3.json")
    parser.add_argument("--mgh-output", help="MGH run folder to create (default: a new temporary folder)")
    parser.add_argument("--skip-mgh", metavar="RUN_DIR", help="reuse a finished MGH run; SB3 copies its config")
    parser.add_argument("--quick", action="store_true", help="smoke run: " + ", ".join(f"{k}={v}"
                                                                                     for k, v in QUICK.items()))
    args = parser.parse_args()
    try:  # before the MGH run, not after it
        import stable_baselines3
    except ImportError:
        raise SystemExit("bench_mgh_vs_sb3: stable-baselines3 is not installed; pip install -e '.[bench]'") from None
    torch.set_num_threads(args.threads)
    load_before, started = os.getloadavg(), time.time()
    if args.skip_mgh:
        run = Path(args.skip_mgh)
        cfg = dataclasses.replace(read_config(run), threads=args.threads)
        print(f"mgh: reusing {run} (real_samples={cfg.real_samples}, eval_every={cfg.eval_every}, "
              f"eval_episodes={cfg.eval_episodes}, seed={cfg.seed}); SB3 uses the same settings")
    else:
        from train.mgh import train

        output = args.mgh_output or str(Path(tempfile.mkdtemp(prefix="mgh_vs_sb3-")) / "mgh")
        cfg = mgh_config(args, output)
        t0 = time.time()
        run = train(cfg)
        print(f"mgh: run in {run} ({time.time() - t0:.0f} s with dataset loading; reuse with --skip-mgh {run})")
    mgh = mgh_result(run)
    torch.set_num_threads(args.threads)
    sb3 = sb3_side(cfg)
    rows = [headline("MGH (ours)", mgh, cfg.success_threshold),
            headline(f"SB3 {stable_baselines3.__version__} DDPG+HER", sb3, cfg.success_threshold)]
    table(rows)
    settings = {k: getattr(cfg, k) for k in ("dataset", "world_model", "real_samples", "eval_every", "eval_episodes",
                                             "seed", "batch_size", "updates_per_episode", "pretrain_updates",
                                             "her_strategy", "her_k", "max_steps", "success_threshold", "threads")}
    machine = {"machine": platform.node(), "cpu": platform.processor() or platform.machine(),
               "cores_available": os.cpu_count(), "python": platform.python_version(),
               "torch_threads": torch.get_num_threads(), "load_average_before": list(load_before),
               "load_average_after": list(os.getloadavg())}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "mgh": mgh, "sb3": sb3, "settings": settings, "quick": args.quick,
                               "wall_s": round(time.time() - started, 1), "machine": machine}, indent=2))
    print(f"-> {out}")


if __name__ == "__main__":
    main()
