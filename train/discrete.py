"""What the discrete-action learners (A2C, A3C, ADQN) share: config, envs, networks, checkpoints, policies.

The defaults are the dissertation's Table 5.1 (``../shared/seeds/002_…`` §5.2):
learning rate 1e-4, discount 0.9, 16 workers, gradient-norm clip 1.0, update
every 50 steps, 1000 training episodes, separate 2x100 MLPs for actor and
critic and one 2x100 MLP for Q. ``--env`` is ``coverage`` (``mghdata/Coverage-v0``)
or any gymnasium id with a discrete action space (the dissertation's CartPole-v1
sanity check).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import yaml
from torch import nn

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.outputs import check_output, remove_path
from train.nets import mlp
from train.provenance import git_revision

ALGOS = ("a2c", "a3c", "adqn")
TEST_TRACE_SEED = 2020
"""The one user movement trace every coverage test flies (dissertation §5.5)."""
FORMAT_VERSION = 1


@dataclass
class RLConfig:
    algo: str
    """a2c, a3c or adqn."""
    output: str
    """Run folder."""
    env: str = "coverage"
    """``coverage`` or a gymnasium env id with discrete actions (e.g. CartPole-v1)."""
    uavs: int = 4
    """Coverage: number of UAV base stations (the joint action space is 5**uavs)."""
    reward: str = "sinr"
    """Coverage: ``sinr`` (mean user SINR dB, the dissertation's) or ``li2019`` (the original's)."""
    env_options: dict = field(default_factory=dict)
    """Extra env settings (coverage: any CoverageConfig field, e.g. grid_size)."""
    episodes: int = 1000
    """Training episodes over all workers together (the unit of --steps for these stages)."""
    lr: float = 1e-4
    lr_schedule: str = "constant"
    """``constant``, or ``linear``: annealed to 0 over the episodes (Mnih et al. 2016; steadies the final policy)."""
    gamma: float = 0.9
    workers: int = 16
    """Parallel environments (A2C) or asynchronous workers (A3C, ADQN)."""
    max_grad_norm: float = 1.0
    update_every: int = 50
    """Steps between gradient updates (A2C/A3C: the n of the n-step return; ADQN: T_update)."""
    hidden: tuple[int, ...] = (100, 100)
    factored: bool = False
    """Coverage: predict per-UAV move logits / Q terms and sum them into the joint ones (5n outputs instead
    of 5**n; not in the dissertation, which uses one output per joint action)."""
    entropy_coef: float = 0.01
    """Entropy bonus of the actor-critics (not in Table 5.1; OpenAI baselines' A2C default)."""
    target_update: int = 1000
    """ADQN: global steps between target-network copies (T_target; the dissertation gives no value)."""
    q_loss: str = "mse"
    """ADQN: ``mse`` (Algorithm 3's squared error) or ``huber`` (DQN's error clipping, Mnih et al. 2015)."""
    epsilon_finals: tuple[float, ...] = (0.1, 0.01, 0.5)
    """ADQN: each worker anneals epsilon from 1 to one of these, by worker index (Mnih et al. 2016)."""
    epsilon_decay: float = 0.5
    """ADQN: fraction of the training episodes over which epsilon anneals."""
    checkpoints: int = 10
    """Checkpoints saved evenly over training (dissertation §5.4: 10)."""
    seed: int = 0
    backend: str = "threads"
    """A3C/ADQN workers: ``threads`` (one process, shared model) or ``ray`` (Ray actors)."""
    ray_address: str | None = None
    """Join this Ray cluster (implies the ray backend); None starts a local Ray when backend is ray."""

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        self.epsilon_finals = tuple(float(e) for e in self.epsilon_finals)
        if self.algo not in ALGOS:
            raise BadArgumentError(f"algorithm must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.ray_address:
            self.backend = "ray"
        if self.backend not in ("threads", "ray"):
            raise BadArgumentError(f"--backend must be threads or ray, got {self.backend!r}")
        for name in ("episodes", "workers", "update_every", "checkpoints", "uavs"):
            if getattr(self, name) < 1:
                raise BadArgumentError(f"--{name.replace('_', '-')} must be at least 1")
        if self.lr_schedule not in ("constant", "linear"):
            raise BadArgumentError(f"lr_schedule must be constant or linear, got {self.lr_schedule!r}")
        if self.factored and self.env != "coverage":
            raise BadArgumentError("--factored needs the coverage env (its actions are the UAVs' joint moves)")
        if not 0 < self.gamma <= 1 or self.lr <= 0:
            raise BadArgumentError("--gamma must be in (0, 1] and --lr positive")


def set_learning_rate(optimiser: torch.optim.Optimizer, cfg: RLConfig, episodes_done: int) -> None:
    """Apply the learning-rate schedule for the episodes finished so far."""
    lr = cfg.lr if cfg.lr_schedule == "constant" else cfg.lr * max(0.0, 1.0 - episodes_done / cfg.episodes)
    for group in optimiser.param_groups:
        group["lr"] = lr


# --- environments ----------------------------------------------------------------------------------

def make_env(cfg: RLConfig, test: bool = False) -> gym.Env:
    """The training env, or (``test``) the coverage test env with its one fixed user trace."""
    if cfg.env == "coverage":
        from mghdata.coverage.env import CoverageEnv

        try:
            return CoverageEnv(n_uavs=cfg.uavs, reward=cfg.reward,
                               fixed_trace_seed=TEST_TRACE_SEED if test else None, **cfg.env_options)
        except (TypeError, ValueError) as exc:
            raise BadArgumentError(f"coverage env: {exc}") from None
    try:
        env = gym.make(cfg.env, **cfg.env_options)
    except gym.error.Error as exc:
        raise BadArgumentError(f"--env {cfg.env}: {exc}") from None
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise BadArgumentError(f"--env {cfg.env} has a {type(env.action_space).__name__} action space; "
                               "these learners need Discrete")
    return env


def episode_extras(info: dict) -> dict:
    """What an episode's last ``info`` adds to its metrics row (coverage: the last step's mean SINR)."""
    return {"last_mean_sinr_db": info["mean_sinr_db"]} if "mean_sinr_db" in info else {}


def env_dims(env: gym.Env) -> tuple[int, int]:
    """Flattened observation size and number of actions."""
    return int(np.prod(env.observation_space.shape)), int(env.action_space.n)


# --- networks --------------------------------------------------------------------------------------

class FactoredJointHead(nn.Module):
    """Joint-action outputs as a sum of per-agent terms: ``out[a] = sum_i h_i[digit_i(a)]``.

    For n agents with k moves each (the coverage env's 5**n joint actions, agent i
    being base-k digit i), the layer predicts n*k numbers instead of k**n. As logits
    this is a product of independent per-UAV categoricals; as Q values an additive
    (VDN-style) decomposition whose argmax is each agent's own argmax.
    """

    def __init__(self, n_in: int, n_agents: int, n_moves: int) -> None:
        super().__init__()
        self.linear = nn.Linear(n_in, n_agents * n_moves)
        joint = torch.arange(n_moves ** n_agents)
        digits = (joint[:, None] // n_moves ** torch.arange(n_agents)) % n_moves
        combine = torch.zeros(len(joint), n_agents * n_moves)
        combine[joint[:, None], torch.arange(n_agents) * n_moves + digits] = 1.0
        self.register_buffer("combine", combine, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x) @ self.combine.T


def output_layer(n_in: int, n_out: int, factors: int | None) -> nn.Module:
    """A linear layer to ``n_out`` actions, or the factored joint head of ``factors`` agents."""
    if not factors:
        return nn.Linear(n_in, n_out)
    n_moves = round(n_out ** (1 / factors))
    if n_moves ** factors != n_out:
        raise BadArgumentError(f"{n_out} actions are not {factors} agents' joint moves")
    return FactoredJointHead(n_in, factors, n_moves)


class ActorCritic(nn.Module):
    """Separate actor (action logits) and critic (state value) MLPs, as §5.2 (no shared trunk)."""

    kind = "actor_critic"

    def __init__(self, n_obs: int, n_actions: int, hidden: tuple[int, ...], factors: int | None = None) -> None:
        super().__init__()
        self.actor = mlp(n_obs, n_actions, hidden, output_layer(hidden[-1] if hidden else n_obs, n_actions, factors))
        self.critic = mlp(n_obs, 1, hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.actor(obs), self.critic(obs).squeeze(-1)


class QNetwork(nn.Module):
    """One MLP from observation to a Q value per action."""

    kind = "q"

    def __init__(self, n_obs: int, n_actions: int, hidden: tuple[int, ...], factors: int | None = None) -> None:
        super().__init__()
        self.q = mlp(n_obs, n_actions, hidden, output_layer(hidden[-1] if hidden else n_obs, n_actions, factors))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.q(obs)


def build_model(cfg: RLConfig, n_obs: int, n_actions: int) -> nn.Module:
    cls = QNetwork if cfg.algo == "adqn" else ActorCritic
    return cls(n_obs, n_actions, cfg.hidden, cfg.uavs if cfg.factored else None)


def sample_actions(logits: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
    """One action per row of ``logits``, drawn by inverse CDF from ``rng`` (cheaper than torch.multinomial)."""
    probs = torch.softmax(logits.double(), -1).numpy()
    cdf = np.cumsum(probs, -1)
    u = rng.random((len(probs), 1)) * cdf[:, -1:]
    return np.minimum((cdf < u).sum(-1), probs.shape[-1] - 1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# --- run folders and checkpoints -------------------------------------------------------------------

class RunFolder:
    """``config.yaml``, ``metrics.jsonl`` (one row per episode), ``checkpoints/`` and ``summary.json``."""

    def __init__(self, cfg: RLConfig, overwrite: bool) -> None:
        self.path = check_output(cfg.output, overwrite)
        remove_path(self.path)
        (self.path / "checkpoints").mkdir(parents=True)
        self.cfg = cfg
        self.started = time.time()
        (self.path / "config.yaml").write_text(yaml.safe_dump(
            {**asdict(self.cfg), "hidden": list(cfg.hidden), "epsilon_finals": list(cfg.epsilon_finals),
             "git_revision": git_revision()}, sort_keys=False))
        self._metrics = (self.path / "metrics.jsonl").open("a")
        self.milestones = sorted({max(1, round(k * cfg.episodes / cfg.checkpoints))
                                  for k in range(1, cfg.checkpoints + 1)})
        self.episodes = 0
        self.moving_average: float | None = None

    def log_episode(self, episode_return: float, **extra: float) -> bool:
        """Record one finished episode; True when a checkpoint is due (a milestone was reached)."""
        self.episodes += 1
        # eq. 5.2: R <- 0.99 R + 0.01 episodic reward, started at the first episode's return
        r = self.moving_average
        self.moving_average = episode_return if r is None else 0.99 * r + 0.01 * episode_return
        row = {"episode": self.episodes, "return": episode_return, "moving_average": self.moving_average,
               "time_s": round(time.time() - self.started, 3), **extra}
        self._metrics.write(json.dumps(row) + "\n")
        self._metrics.flush()
        return self.episodes in self.milestones

    def save_checkpoint(self, model: nn.Module, n_obs: int, n_actions: int) -> Path:
        path = self.path / "checkpoints" / f"episode-{self.episodes:06d}.safetensors"
        save_checkpoint(path, model, self.cfg, n_obs, n_actions, episode=self.episodes)
        return path

    def finish(self, wall_time_s: float | None = None, **summary: object) -> None:
        """Write summary.json; ``wall_time_s`` defaults to the time since the folder was made."""
        self._metrics.close()
        wall = time.time() - self.started if wall_time_s is None else wall_time_s
        summary = {"episodes": self.episodes, "wall_time_s": round(wall, 2),
                   "final_moving_average": self.moving_average, **summary}
        (self.path / "summary.json").write_text(json.dumps(summary, indent=2))


def save_checkpoint(path: Path, model: nn.Module, cfg: RLConfig, n_obs: int, n_actions: int, episode: int) -> None:
    """Weights as safetensors; algorithm, shapes and the env settings in a JSON sidecar."""
    from safetensors.torch import save_file

    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(path))
    sidecar = {"format_version": FORMAT_VERSION, "algo": cfg.algo, "kind": model.kind, "n_obs": n_obs,
               "n_actions": n_actions, "hidden": list(cfg.hidden), "episode": episode, "env": cfg.env,
               "uavs": cfg.uavs, "reward": cfg.reward, "env_options": cfg.env_options,
               "factors": cfg.uavs if cfg.factored else None}
    path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2))


def checkpoints_of(run: str | Path) -> list[Path]:
    """A run's checkpoints in training order; a file is its own list."""
    run = Path(run)
    if run.is_file():
        return [run]
    if not run.exists():
        raise BadInputError("no such run folder or checkpoint", run)
    found = sorted((run / "checkpoints").glob("episode-*.safetensors"))
    if not found:
        raise BadInputError("is not a run folder with checkpoints (expected checkpoints/episode-*.safetensors)", run)
    return found


class DiscretePolicy:
    """A trained checkpoint as a callable ``obs -> action``.

    Q networks act greedily (§5.5: ADQN takes no random actions at test); actor
    policies sample from their distribution unless ``deterministic``.
    """

    def __init__(self, model: nn.Module, meta: dict, deterministic: bool = False, seed: int = 0) -> None:
        self.model, self.meta, self.deterministic = model.eval(), meta, deterministic
        self._rng = np.random.default_rng(seed)

    @classmethod
    def load(cls, path: str | Path, deterministic: bool = False, seed: int = 0) -> DiscretePolicy:
        """Load a checkpoint file, or a run folder's last checkpoint; damage is a clear error."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        path = checkpoints_of(path)[-1]
        sidecar = path.with_suffix(".json")
        try:
            meta = json.loads(sidecar.read_text())
            model_cls = {"actor_critic": ActorCritic, "q": QNetwork}[meta["kind"]]
            model = model_cls(int(meta["n_obs"]), int(meta["n_actions"]), tuple(meta["hidden"]), meta.get("factors"))
        except FileNotFoundError:
            raise BadInputError("checkpoint has no JSON sidecar beside it", sidecar) from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise BadInputError("checkpoint sidecar is damaged or not an mghdata RL checkpoint", sidecar) from None
        try:
            model.load_state_dict(load_file(str(path)))
        except (SafetensorError, RuntimeError, OSError) as exc:
            raise BadInputError(f"cannot load checkpoint weights ({str(exc).splitlines()[0]})", path) from None
        return cls(model, meta, deterministic, seed)

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> int:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
        if self.meta["kind"] == "q":
            return int(self.model(x).argmax(-1))
        logits = self.model.actor(x)
        if self.deterministic:
            return int(logits.argmax(-1))
        return int(sample_actions(logits, self._rng)[0])
