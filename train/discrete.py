"""What the discrete-action learners (A2C, A3C, ADQN) share: config, envs, networks, run folders, checkpoints,
policies.

The defaults are the dissertation's Table 5.1 (``../shared/seeds/002_…`` §5.2):
learning rate 1e-4, discount 0.9, 16 workers, gradient-norm clip 1.0, update
every 50 steps, 1000 training episodes, separate 2x100 MLPs for actor and
critic and one 2x100 MLP for Q. ``--env`` is ``coverage`` (``mghdata/Coverage-v0``)
or any gymnasium id with a discrete action space (the dissertation's CartPole-v1
sanity check).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from mghdata.coverage.env import DEFAULT_PRESET
from mghdata.coverage.sim import PRESETS, REWARDS
from mghdata.errors import BadArgumentError, BadInputError
from mghdata.schema import (
    Device,
    Discount,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Probability,
    Seed,
    check_config,
)
from train.checkpoint import load_sidecar, load_state, load_weights, save_weights
from train.nets import mlp
from train.run import Run, torch_device

ALGOS = ("a2c", "a3c", "adqn")
TEST_TRACE_SEED = 2020
"""The one user movement trace every coverage test flies (dissertation §5.5)."""
FORMAT_VERSION = 1
ASYNC_ALGOS = ("a3c", "adqn")
WHAT = "RL policy"
"""What the checkpoint errors call these files."""


@dataclass
class RLConfig:
    algo: Literal[ALGOS]
    """a2c, a3c or adqn."""
    output: str
    """Run folder."""
    env: str = "coverage"
    """``coverage`` or a gymnasium env id with discrete actions (e.g. CartPole-v1)."""
    uavs: PositiveInt = 4
    """Coverage: number of UAV base stations (the joint action space is 5**uavs)."""
    preset: Literal[tuple(PRESETS)] = DEFAULT_PRESET
    """Coverage: ``li2019`` (the original code's environment) or ``dissertation`` (its text read literally)."""
    reward: Literal[REWARDS] | None = None
    """Coverage: None (the preset's), ``sinr`` (mean user SINR dB), ``li2019`` (max(meanSINR/20 - newOutages/users,
    -1)) or ``fork`` (max(meanSINR/40, -1), the dissertation's fork)."""
    env_options: dict = field(default_factory=dict)
    """Extra env settings (coverage: any CoverageConfig field, e.g. grid_size)."""
    episodes: PositiveInt = 1000
    """Training episodes over all workers together (the unit of --steps for these stages)."""
    lr: PositiveFloat = 1e-4
    """Adam's learning rate (Table 5.1)."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """``constant``, or ``linear``: annealed to 0 over the episodes (Mnih et al. 2016; steadies the final policy)."""
    gamma: Discount = 0.9
    """Discount factor (Table 5.1)."""
    workers: PositiveInt = 16
    """Parallel environments (A2C) or asynchronous workers (A3C, ADQN)."""
    max_grad_norm: PositiveFloat = 1.0
    """Gradients are clipped to this global norm before each update (Table 5.1)."""
    update_every: PositiveInt = 50
    """Steps between gradient updates (A2C/A3C: the n of the n-step return; ADQN: T_update)."""
    hidden: tuple[PositiveInt, ...] = (100, 100)
    """Hidden widths of each MLP (actor, critic, Q; §5.2: 2x100)."""
    factored: bool = False
    """Coverage: predict per-UAV move logits / Q terms and sum them into the joint ones (5n outputs instead
    of 5**n; not in the dissertation, which uses one output per joint action)."""
    encoder: Literal["mlp", "groups"] = "mlp"
    """Coverage: ``mlp`` (Table 5.1's MLPs on the flat state) or ``groups`` (per-UAV features of Li et al.'s state,
    one head shared by the UAVs, :mod:`train.coverage_encoder`; not in the dissertation; implies --factored)."""
    dueling: bool = False
    """ADQN with ``--encoder groups``: each UAV's Q terms as a value plus mean-free advantages (Wang et al. 2016),
    so the small gaps between one step's moves are learned apart from the large state value."""
    entropy_coef: NonNegativeFloat = 0.01
    """Entropy bonus of the actor-critics (not in Table 5.1; OpenAI baselines' A2C default)."""
    target_update: PositiveInt = 1000
    """ADQN: global steps between target-network copies (T_target; the dissertation gives no value)."""
    q_target: Literal["one-step", "n-step"] = "one-step"
    """ADQN: ``one-step`` (Algorithm 3's double-Q target) or ``n-step`` (asynchronous n-step Q-learning, Mnih et al.
    2016: rewards summed over the ``update_every``-step rollout, then the double-Q value; not in the dissertation)."""
    advantage_learning: Probability = 0.0
    """ADQN: alpha of advantage learning (Bellemare et al. 2016; 0: off, as the dissertation): targets lowered by
    alpha * (V(s) - Q(s, a)), widening the gap between the greedy move and the others."""
    average_policy: Probability = 0.0
    """A3C/ADQN: tau of a Polyak average of the weights (``avg += tau * (w - avg)`` after every push), saved as
    the checkpoints' policy instead of the last weights (0: off, as the dissertation). A greedy policy whose moves
    differ by little then follows the average of the last ~1/tau updates, not the latest one's error."""
    q_loss: Literal["mse", "huber"] = "mse"
    """ADQN: ``mse`` (Algorithm 3's squared error) or ``huber`` (DQN's error clipping, Mnih et al. 2015)."""
    epsilon_finals: tuple[Probability, ...] = (0.1, 0.01, 0.5)
    """ADQN: each worker anneals epsilon from 1 to one of these, by worker index (Mnih et al. 2016)."""
    epsilon_decay: Discount = 0.5
    """ADQN: fraction of the training episodes over which epsilon anneals."""
    checkpoints: PositiveInt = 10
    """Checkpoints saved evenly over training (dissertation §5.4: 10)."""
    seed: Seed = 0
    """Seeds the weights, the environments and the action sampling."""
    backend: Literal["threads", "ray"] = "threads"
    """A3C/ADQN workers: ``threads`` (one process, shared model) or ``ray`` (Ray actors)."""
    ray_address: str | None = None
    """Join this Ray cluster (implies the ray backend); None starts a local Ray when backend is ray."""
    device: Device = "cpu"
    """``cpu`` or ``cuda`` (A2C only: the asynchronous workers share a CPU model); ``auto`` is the CPU, which
    runs these small MLPs faster than a GPU's kernel launches."""

    def __post_init__(self) -> None:
        check_config(self)
        if self.ray_address:
            self.backend = "ray"
        if self.encoder == "groups":
            self.factored = True
        if self.dueling and (self.algo != "adqn" or self.encoder != "groups"):
            raise BadArgumentError("--dueling is for adqn with --encoder groups")
        if self.q_target != "one-step" and self.algo != "adqn":
            raise BadArgumentError("--q-target is for adqn (a2c and a3c already learn from n-step returns)")
        if self.average_policy and self.algo not in ASYNC_ALGOS:
            raise BadArgumentError("--average-policy is for the asynchronous learners (a3c, adqn)")
        if self.advantage_learning and self.algo != "adqn":
            raise BadArgumentError("--advantage-learning is for adqn")
        if self.factored and self.env != "coverage":
            raise BadArgumentError(f"--{'encoder groups' if self.encoder == 'groups' else 'factored'} needs the "
                                   "coverage env (its actions are the UAVs' joint moves)")
        if self.device == "auto":
            self.device = "cpu"
        if self.device == "cuda" and self.algo in ASYNC_ALGOS:
            raise BadArgumentError(f"--device cuda: {self.algo}'s asynchronous workers share one CPU model; "
                                   "use --device cpu (or a2c)")
        self.device = torch_device(self.device).type


def set_learning_rate(optimiser: torch.optim.Optimizer, cfg: RLConfig, episodes_done: int) -> None:
    """Apply the learning-rate schedule for the episodes finished so far."""
    lr = cfg.lr if cfg.lr_schedule == "constant" else cfg.lr * max(0.0, 1.0 - episodes_done / cfg.episodes)
    for group in optimiser.param_groups:
        group["lr"] = lr


# --- environments ----------------------------------------------------------------------------------

def coverage_settings(meta: dict) -> dict:
    """``CoverageEnv`` keyword arguments from a run's config or a checkpoint's sidecar (runs from before presets
    flew the ``dissertation`` environment)."""
    reward = {"reward": meta["reward"]} if meta.get("reward") else {}
    return {"preset": meta.get("preset", "dissertation"), "n_uavs": meta.get("uavs", 4), **reward,
            **(meta.get("env_options") or {})}


def make_env(cfg: RLConfig) -> gym.Env:
    """The training env."""
    if cfg.env == "coverage":
        from mghdata.coverage.env import CoverageEnv

        try:
            return CoverageEnv(**coverage_settings(vars(cfg)))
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

class JointSum(nn.Module):
    """Per-agent terms (B, n*k) -> joint-action ones (B, k**n): ``out[a] = sum_i h_i[digit_i(a)]``.

    For n agents with k moves each (the coverage env's 5**n joint actions, agent i
    being base-k digit i). As logits this is a product of independent per-UAV
    categoricals; as Q values an additive (VDN-style) decomposition whose argmax is
    each agent's own argmax.
    """

    def __init__(self, n_agents: int, n_moves: int) -> None:
        super().__init__()
        joint = torch.arange(n_moves ** n_agents)
        digits = (joint[:, None] // n_moves ** torch.arange(n_agents)) % n_moves
        combine = torch.zeros(len(joint), n_agents * n_moves)
        combine[joint[:, None], torch.arange(n_agents) * n_moves + digits] = 1.0
        self.register_buffer("combine", combine, persistent=False)

    def forward(self, terms: torch.Tensor) -> torch.Tensor:
        return terms @ self.combine.T


class FactoredJointHead(nn.Module):
    """A linear layer to n*k per-agent terms summed into the k**n joint outputs (:class:`JointSum`)."""

    def __init__(self, n_in: int, n_agents: int, n_moves: int) -> None:
        super().__init__()
        self.linear = nn.Linear(n_in, n_agents * n_moves)
        self.joint = JointSum(n_agents, n_moves)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.joint(self.linear(x))


def agent_moves(n_actions: int, factors: int) -> int:
    """Moves per agent of a joint action space of ``factors`` agents."""
    n_moves = round(n_actions ** (1 / factors))
    if n_moves ** factors != n_actions:
        raise BadArgumentError(f"{n_actions} actions are not {factors} agents' joint moves")
    return n_moves


def output_layer(n_in: int, n_out: int, factors: int | None) -> nn.Module:
    """A linear layer to ``n_out`` actions, or the factored joint head of ``factors`` agents."""
    if not factors:
        return nn.Linear(n_in, n_out)
    return FactoredJointHead(n_in, factors, agent_moves(n_out, factors))


def group_networks(n_obs: int, n_actions: int, hidden: tuple[int, ...], n_uavs: int,
                   dueling: bool = False) -> tuple[nn.Module, nn.Module]:
    """``--encoder groups``: a joint-action head (one MLP shared by the UAV slots, its terms summed; ``dueling``:
    each slot's terms a value plus mean-free advantages) and a state value (one MLP shared by the slots, summed),
    both on :class:`~train.coverage_encoder.GroupFeatures` of the association state."""
    from train.coverage_encoder import Dueling, GroupFeatures, PerUAV, SumSlots, group_feature_size

    grid = math.isqrt(n_obs // (n_uavs + 1))
    if (n_uavs + 1) * grid * grid != n_obs:
        raise BadArgumentError(f"--encoder groups needs Li et al.'s state of {n_uavs + 1} square grids "
                               f"(--preset li2019); got {n_obs} numbers")
    size, n_moves = group_feature_size(n_uavs), agent_moves(n_actions, n_uavs)

    def per_uav(n_out: int) -> nn.Module:
        return PerUAV(nn.Sequential(*mlp(size, n_out, hidden)[1:]))  # no Flatten: the slots stay apart

    terms = [per_uav(n_moves + 1), Dueling(n_uavs)] if dueling else [per_uav(n_moves)]
    joint = nn.Sequential(GroupFeatures(n_uavs, grid), *terms, JointSum(n_uavs, n_moves))
    # the value as a sum over UAV slots, as the reward is a sum over their users (mean SINR, new outages)
    value = nn.Sequential(GroupFeatures(n_uavs, grid), per_uav(1), SumSlots())
    return joint, value


class ActorCritic(nn.Module):
    """Separate actor (action logits) and critic (state value) networks, as §5.2 (no shared trunk): 2x100 MLPs on
    the flat state, or ``encoder="groups"``'s (:func:`group_networks`, ``factors`` = the UAVs)."""

    kind = "actor_critic"

    def __init__(self, n_obs: int, n_actions: int, hidden: tuple[int, ...], factors: int | None = None,
                 encoder: str = "mlp") -> None:
        super().__init__()
        if encoder == "groups":
            self.actor, self.critic = group_networks(n_obs, n_actions, hidden, factors)
        else:
            self.actor = mlp(n_obs, n_actions, hidden, output_layer(hidden[-1] if hidden else n_obs, n_actions,
                                                                    factors))
            self.critic = mlp(n_obs, 1, hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.actor(obs), self.critic(obs).squeeze(-1)


class QNetwork(nn.Module):
    """A network from observation to a Q value per action (an MLP, or ``encoder="groups"``'s summed per-UAV
    terms, ``dueling`` or not)."""

    kind = "q"

    def __init__(self, n_obs: int, n_actions: int, hidden: tuple[int, ...], factors: int | None = None,
                 encoder: str = "mlp", dueling: bool = False) -> None:
        super().__init__()
        if encoder == "groups":
            self.q = group_networks(n_obs, n_actions, hidden, factors, dueling)[0]
        else:
            self.q = mlp(n_obs, n_actions, hidden, output_layer(hidden[-1] if hidden else n_obs, n_actions, factors))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.q(obs)


def build_model(cfg: RLConfig, n_obs: int, n_actions: int) -> nn.Module:
    factors = cfg.uavs if cfg.factored else None
    if cfg.algo == "adqn":
        return QNetwork(n_obs, n_actions, cfg.hidden, factors, cfg.encoder, cfg.dueling)
    return ActorCritic(n_obs, n_actions, cfg.hidden, factors, cfg.encoder)


def sample_actions(logits: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
    """One action per row of ``logits``, drawn by inverse CDF from ``rng`` (cheaper than torch.multinomial)."""
    probs = torch.softmax(logits.double(), -1).cpu().numpy()
    cdf = np.cumsum(probs, -1)
    u = rng.random((len(probs), 1)) * cdf[:, -1:]
    return np.minimum((cdf < u).sum(-1), probs.shape[-1] - 1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# --- run folders and checkpoints -------------------------------------------------------------------

class EpisodeLog:
    """A stage's :class:`train.run.Run` and its episodes: one ``metrics.jsonl`` row and TensorBoard point each,
    the eq. 5.2 moving average, the checkpoint milestones and the trainer state that ``resume`` continues from."""

    def __init__(self, cfg: RLConfig, overwrite: bool = False, resume: bool = False) -> None:
        self.cfg = cfg
        self.run = Run(cfg, overwrite=overwrite, resume=resume, budget="episodes")
        self.path = self.run.path
        self.milestones = sorted({max(1, round(k * cfg.episodes / cfg.checkpoints))
                                  for k in range(1, cfg.checkpoints + 1)})
        self.episodes = 0
        self.moving_average: float | None = None
        self.elapsed_before = 0.0
        """Training time of the sessions before a resume (rows' ``time_s`` and the summary count it)."""

    def elapsed(self) -> float:
        return time.time() - self.run.started + self.elapsed_before

    def log_episode(self, episode_return: float, row: dict, losses: dict | None = None) -> bool:
        """Record one finished episode (``row``: the row's further fields; ``losses``: the update's, charted
        under losses/); True when a checkpoint is due (a milestone was reached)."""
        self.episodes += 1
        # eq. 5.2: R <- 0.99 R + 0.01 episodic reward, started at the first episode's return
        r = self.moving_average
        self.moving_average = episode_return if r is None else 0.99 * r + 0.01 * episode_return
        self.run.log({"episode": self.episodes, "return": episode_return, "moving_average": self.moving_average,
                      "time_s": round(self.elapsed(), 3), **row})
        self.run.scalars(self.episodes, {
            "charts/episode_return": episode_return, "charts/moving_average": self.moving_average,
            "charts/last_mean_sinr_db": row.get("last_mean_sinr_db"),  # coverage only (None is not charted)
            **{f"losses/{k}": v for k, v in (losses or {}).items()}})
        return self.episodes in self.milestones

    def save(self, model: nn.Module, n_obs: int, n_actions: int, trainer: dict) -> Path:
        """This episode's checkpoint, then the trainer state (``trainer``: models, optimiser, counters) to resume
        from it."""
        path = self.run.checkpoints / f"episode-{self.episodes:06d}.safetensors"
        save_checkpoint(path, model, self.cfg, n_obs, n_actions, episode=self.episodes)
        self.run.save_trainer({"algo": self.cfg.algo, "episodes": self.episodes,
                               "moving_average": self.moving_average, "elapsed_s": self.elapsed(), **trainer})
        return path

    def resume(self, **parts: nn.Module | torch.optim.Optimizer | np.random.Generator) -> dict:
        """Load the last checkpoint's trainer state into ``parts`` (:meth:`restore`) and return it. Only then are
        the rows, checkpoints and TensorBoard points written after it (by a run stopped before its next one)
        dropped, so the run goes on from there as if never stopped, and a refused resume changes nothing."""
        state = self.run.load_trainer(self.cfg.device)
        if state.get("algo") != self.cfg.algo:
            raise BadInputError(f"cannot be resumed as {self.cfg.algo}: it is a {state.get('algo')!r} run",
                                self.run.trainer_path)
        try:
            self.episodes, self.elapsed_before = int(state["episodes"]), float(state["elapsed_s"])
            self.moving_average = None if state["moving_average"] is None else float(state["moving_average"])
        except (KeyError, TypeError, ValueError):
            raise self.unfit("episode counters") from None
        self.restore(state, **parts)
        self.run.rewind("episode", self.episodes, step=self.episodes + 1)
        for path in self.run.checkpoints.glob("episode-*.safetensors"):  # policies saved after it
            number = path.stem.removeprefix("episode-")
            if number.isdigit() and int(number) > self.episodes:
                path.unlink()
                path.with_suffix(".json").unlink(missing_ok=True)
        return state

    def restore(self, state: dict, **parts: nn.Module | torch.optim.Optimizer | np.random.Generator) -> None:
        """Load ``state[name]`` into each named part (:meth:`train.run.Run.restore`, and random generators); a
        state that does not fit is one line."""
        for name, rng in [(k, v) for k, v in parts.items() if isinstance(v, np.random.Generator)]:
            try:
                rng.bit_generator.state = state[name]
            except (KeyError, TypeError, ValueError):
                raise self.unfit(name) from None
        self.run.restore(state, **{k: v for k, v in parts.items() if not isinstance(v, np.random.Generator)})

    def unfit(self, key: str, detail: str = "") -> BadInputError:
        """The one-line error for a trainer checkpoint whose ``key`` is missing or does not fit this config."""
        return BadInputError(f"cannot be resumed: its trainer checkpoint's {key} is missing or does not fit this "
                             f"config{f' ({detail})' if detail else ''}", self.run.trainer_path)

    def finish(self, wall_time_s: float | None = None, **summary: object) -> Path:
        """Write summary.json; ``wall_time_s`` (this session's) defaults to the time since the folder was opened,
        and the sessions before a resume are added to it."""
        wall = (time.time() - self.run.started if wall_time_s is None else wall_time_s) + self.elapsed_before
        return self.run.finish({"episodes": self.episodes, "wall_time_s": round(wall, 2),
                                "final_moving_average": self.moving_average, **summary})

    def __enter__(self) -> EpisodeLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # however training ended, the rows and scalars so far are on disk (a run failed before its first
        # checkpoint goes: see :class:`train.run.Run`)
        self.run.close(failed=exc_type is not None)


def save_checkpoint(path: Path, model: nn.Module, cfg: RLConfig, n_obs: int, n_actions: int, episode: int) -> None:
    """Weights as safetensors; algorithm, shapes and the env settings in a JSON sidecar."""
    save_weights(path, model.state_dict(), {
        "format_version": FORMAT_VERSION, "algo": cfg.algo, "kind": model.kind, "n_obs": n_obs,
        "n_actions": n_actions, "hidden": list(cfg.hidden), "episode": episode, "env": cfg.env,
        "uavs": cfg.uavs, "preset": cfg.preset, "reward": cfg.reward, "env_options": cfg.env_options,
        "factors": cfg.uavs if cfg.factored else None, "encoder": cfg.encoder,
        "dueling": cfg.dueling})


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


MODELS: dict[str, type[nn.Module]] = {"actor_critic": ActorCritic, "q": QNetwork}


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
        path = checkpoints_of(path)[-1]
        meta = load_sidecar(path, WHAT, kinds=tuple(MODELS), format_version=FORMAT_VERSION)
        try:
            dueling = {"dueling": bool(meta.get("dueling"))} if meta["kind"] == "q" else {}
            model = MODELS[meta["kind"]](int(meta["n_obs"]), int(meta["n_actions"]), tuple(meta["hidden"]),
                                         meta.get("factors"), meta.get("encoder", "mlp"), **dueling)
        except (KeyError, TypeError, ValueError, BadArgumentError):
            raise BadInputError(f"sidecar is damaged or not an mghdata {WHAT}", path.with_suffix(".json")) from None
        load_state(model, load_weights(path, "checkpoint"), path, "checkpoint")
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
