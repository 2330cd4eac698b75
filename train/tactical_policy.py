"""The hybrid-action actor-critic that BC trains and PPO fine-tunes (paper ``001_…`` §4.2–4.3).

An agent acts with a continuous manoeuvre (a Gaussian around a tanh mean, state-independent std,
0.3 by default as the paper) and one or more categorical tactical heads whose invalid actions are
masked out. Two layouts, one network class:

- ``hybrid`` (§4.2): one tactical head over every tactical action (the env's ``single`` layout)
  and one critic; the two parts' surrogate losses are summed;
- ``four-worker`` (§4.3): three tactical heads, one per group (self-sensor, entity fire-sensor,
  entity message: the env's ``groups`` layout, several tactical actions in one step), and four
  critics, one per worker (manoeuvre first), each on its own reward.

Every head is its own MLP (the paper's independent actors). Agents share one network
(parameter sharing) or have one each; the critic sees the agent's local observation or, with a
centralised critic, the global state and the agent's one-hot index.

Weights live in safetensors with a JSON sidecar (the :class:`PolicySpec` and the names of every
input and tactical output), so a BC checkpoint starts PPO and a policy of one scenario starts
another (:func:`transfer_state` matches inputs and outputs by name).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mghdata.errors import BadInputError
from mghdata.tactical.actions import TacticalLayout
from train.checkpoint import load_sidecar, load_state, load_weights, save_weights
from train.nets import mlp

FORMAT_VERSION = 1
ALGOS = ("hybrid", "four-worker")
WORKERS = ("manoeuvre", "self-sensor", "fire-sensor", "message")
"""The four workers of §4.3, in head order."""
POLICY_FILE = "policy.safetensors"
KIND = "tactical_actor_critic"
"""The ``kind`` of a tactical policy's sidecar."""


@dataclass(frozen=True)
class PolicySpec:
    """Shapes of one actor-critic; generic enough for a toy task or ``Pendulum-v1`` (no tactical heads)."""

    obs_size: int
    critic_size: int
    action_dim: int = 3
    tactical_sizes: tuple[int, ...] = ()
    n_critics: int = 1
    """1 (every head on one critic) or one per head (head i on critic i)."""
    n_agents: int = 1
    shared: bool = True
    """Parameter sharing: one network for every agent."""
    hidden: tuple[int, ...] = (64, 64)
    std: float = 0.3
    learn_std: bool = False
    """Paper: a fixed std of 0.3; ``True`` learns a state-independent log-std from there."""
    obs_names: tuple[str, ...] = ()
    tactical_names: tuple[tuple[str, ...], ...] = ()
    """Per tactical head, the name of each action (for transfer between scenarios)."""
    extra: dict = field(default_factory=dict, hash=False, compare=False)
    """Free-form facts for the reader (scenario, algo, critic kind); not used by the network."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "tactical_sizes", tuple(int(n) for n in self.tactical_sizes))
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "obs_names", tuple(self.obs_names))
        object.__setattr__(self, "tactical_names", tuple(tuple(n) for n in self.tactical_names))
        if self.n_critics not in (1, self.n_heads):
            raise ValueError(f"n_critics must be 1 or the number of heads ({self.n_heads}), not {self.n_critics}")

    @property
    def n_heads(self) -> int:
        """The manoeuvre head plus the tactical heads."""
        return 1 + len(self.tactical_sizes)

    @property
    def mask_size(self) -> int:
        return sum(self.tactical_sizes)

    def channel_of_head(self) -> list[int]:
        """Which critic (and reward channel) judges each head."""
        return [0] * self.n_heads if self.n_critics == 1 else list(range(self.n_heads))

    def to_json(self) -> dict:
        d = asdict(self)
        return {**d, "tactical_sizes": list(self.tactical_sizes), "hidden": list(self.hidden),
                "obs_names": list(self.obs_names), "tactical_names": [list(n) for n in self.tactical_names]}

    @classmethod
    def from_json(cls, d: dict) -> PolicySpec:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def _layer_init(layer: nn.Module, std: float) -> None:
    """CleanRL's PPO initialisation: orthogonal weights, zero bias."""
    if isinstance(layer, nn.Linear):
        nn.init.orthogonal_(layer.weight, std)
        nn.init.zeros_(layer.bias)


def _net(n_in: int, n_out: int, hidden: tuple[int, ...], out_std: float, out: nn.Module | None = None) -> nn.Sequential:
    net = mlp(n_in, n_out, hidden, activation=nn.Tanh)
    for layer in net:
        _layer_init(layer, math.sqrt(2))
    _layer_init(net[-1], out_std)
    if out is not None:
        net.append(out)
    return net


class AgentNet(nn.Module):
    """One agent's heads and critics: ``manoeuvre`` (tanh mean), ``tactical[i]`` (logits), ``critics[k]``."""

    def __init__(self, spec: PolicySpec) -> None:
        super().__init__()
        h = spec.hidden
        self.manoeuvre = _net(spec.obs_size, spec.action_dim, h, 0.01, nn.Tanh())
        self.tactical = nn.ModuleList(_net(spec.obs_size, n, h, 0.01) for n in spec.tactical_sizes)
        self.critics = nn.ModuleList(_net(spec.critic_size, 1, h, 1.0) for _ in range(spec.n_critics))
        log_std = torch.full((spec.action_dim,), math.log(spec.std))
        if spec.learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)


@dataclass
class Heads:
    """The action distributions of a batch of agents: arrays are (N, ...)."""

    mean: torch.Tensor
    log_std: torch.Tensor
    logits: list[torch.Tensor]
    """Masked: invalid actions at -1e9."""

    def sample(self, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        noise = torch.randn(self.mean.shape, generator=generator)
        raw = self.mean + noise * self.log_std.exp()
        if not self.logits:
            return raw, torch.zeros((len(raw), 0), dtype=torch.long)
        tactical = [torch.multinomial(torch.softmax(lg, -1), 1, generator=generator)[:, 0] for lg in self.logits]
        return raw, torch.stack(tactical, -1)

    def mode(self) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.logits:
            return self.mean, torch.zeros((len(self.mean), 0), dtype=torch.long)
        return self.mean, torch.stack([lg.argmax(-1) for lg in self.logits], -1)

    def log_prob(self, raw: torch.Tensor, tactical: torch.Tensor) -> torch.Tensor:
        """(N, heads): the manoeuvre's Gaussian log-density (summed over its dims), each head's log-probability."""
        std = self.log_std.exp()
        gauss = (-((raw - self.mean) ** 2) / (2 * std**2) - self.log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        cats = [torch.log_softmax(lg, -1).gather(-1, tactical[:, i:i + 1])[:, 0] for i, lg in enumerate(self.logits)]
        return torch.stack([gauss, *cats], -1)

    def entropy(self) -> torch.Tensor:
        """(N, heads)."""
        gauss = (0.5 + 0.5 * math.log(2 * math.pi) + self.log_std).sum(-1).expand(len(self.mean))
        cats = []
        for lg in self.logits:
            p = torch.softmax(lg, -1)
            cats.append(-(p * torch.log_softmax(lg, -1)).sum(-1))
        return torch.stack([gauss, *cats], -1)


MASKED = -1e9


class TacticalActorCritic(nn.Module):
    """Every agent's :class:`AgentNet` (one when shared). Inputs keep the agent axis: (..., A, D)."""

    def __init__(self, spec: PolicySpec) -> None:
        super().__init__()
        self.spec = spec
        self.nets = nn.ModuleList(AgentNet(spec) for _ in range(1 if spec.shared else spec.n_agents))

    def _per_agent(self, x: torch.Tensor, fn) -> torch.Tensor:  # noqa: ANN001 - fn(net, rows) -> tensor
        """Apply ``fn(net, (N, D))`` to every agent's rows of ``x`` (..., A, D); results (..., A, ...)."""
        lead = x.shape[:-2]
        if len(self.nets) == 1:
            out = fn(self.nets[0], x.reshape(-1, x.shape[-1]))
            return out.reshape(*lead, x.shape[-2], *out.shape[1:])
        outs = [fn(net, x[..., a, :].reshape(-1, x.shape[-1])) for a, net in enumerate(self.nets)]
        return torch.stack([o.reshape(*lead, *o.shape[1:]) for o in outs], len(lead))

    def heads(self, obs: torch.Tensor, mask: torch.Tensor | None) -> Heads:
        """Distributions for obs (..., A, D) and flat masks (..., A, M), flattened to N = prod(...) * A rows."""
        spec = self.spec
        mean = self._per_agent(obs, lambda net, o: net.manoeuvre(o)).reshape(-1, spec.action_dim)
        log_std = self._per_agent(obs, lambda net, o: net.log_std.expand(len(o), -1)).reshape(-1, spec.action_dim)
        logits = []
        if spec.tactical_sizes:
            flat_mask = None if mask is None else mask.reshape(-1, spec.mask_size) > 0
            start = 0
            for i, n in enumerate(spec.tactical_sizes):
                lg = self._per_agent(obs, lambda net, o, i=i: net.tactical[i](o)).reshape(-1, n)
                if flat_mask is not None:
                    lg = lg.masked_fill(~flat_mask[:, start:start + n], MASKED)
                logits.append(lg)
                start += n
        return Heads(mean, log_std, logits)

    def values(self, critic_in: torch.Tensor) -> torch.Tensor:
        """(..., A, n_critics) from critic inputs (..., A, C)."""
        return self._per_agent(critic_in, lambda net, c: torch.cat([v(c) for v in net.critics], -1))

    def actor_parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if ".critics." not in n]

    def critic_parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if ".critics." in n]


# --- files ---------------------------------------------------------------------------------------------

def save_policy(path: str | Path, model: TacticalActorCritic, **facts: object) -> Path:
    """Weights to ``path`` (safetensors), the spec and ``facts`` to the JSON sidecar beside it."""
    return save_weights(path, model.state_dict(), {"format_version": FORMAT_VERSION, "kind": KIND,
                                                   "spec": model.spec.to_json(), **facts})


def policy_file(run: str | Path) -> Path:
    """A run folder's ``policy.safetensors``, or the file itself."""
    run = Path(run)
    path = run / POLICY_FILE if run.is_dir() else run
    if not run.exists():
        raise BadInputError("no such run folder or policy file", run)
    if not path.exists():
        raise BadInputError(f"is not a BC/PPO run folder (no {POLICY_FILE})", run)
    return path


def load_policy(run: str | Path) -> tuple[TacticalActorCritic, dict]:
    """A saved actor-critic and its sidecar; a damaged or foreign file is a one-line error."""
    path = policy_file(run)
    meta = load_sidecar(path, "policy", kinds=(KIND,), format_version=FORMAT_VERSION)
    try:
        model = TacticalActorCritic(PolicySpec.from_json(meta["spec"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInputError(f"sidecar is damaged or not an mghdata policy ({exc.__class__.__name__})",
                            path.with_suffix(".json")) from None
    load_state(model, load_weights(path, "policy"), path, "policy")
    return model, meta


def transfer_state(source: TacticalActorCritic, target: TacticalActorCritic) -> list[str]:
    """Copy ``source``'s weights into ``target``, matching inputs and tactical outputs by name.

    Equal shapes are copied as they are. Where the scenarios differ (another number of entities,
    of friends), the first layer of each actor takes the source's columns for the inputs both
    have (``own.*``, ``other{k}.*``) and zeros for new ones, and each tactical head's output layer
    takes the source's rows for the actions both have (``fire_ir@enemy0``...), so the target
    starts acting as the source on what they share. Local critics (on the observation) map like
    the actors; a centralised critic is copied only when its shape agrees (PPO warms the critic up
    anyway). Returns the names of what could not be copied.
    """
    s_spec, t_spec = source.spec, target.spec
    if s_spec.hidden != t_spec.hidden or len(s_spec.tactical_sizes) != len(t_spec.tactical_sizes):
        raise BadInputError(f"cannot start from a policy with hidden {s_spec.hidden} and "
                            f"{len(s_spec.tactical_sizes)} tactical heads: this one has {t_spec.hidden} and "
                            f"{len(t_spec.tactical_sizes)}", "--init")
    if len(source.nets) != len(target.nets) and len(source.nets) != 1:
        raise BadInputError("cannot start a shared policy from one with a network per agent", "--init")
    src_cols = {n: i for i, n in enumerate(s_spec.obs_names)}
    col_map = [(j, src_cols[n]) for j, n in enumerate(t_spec.obs_names) if n in src_cols]
    local_critics = s_spec.critic_size == s_spec.obs_size and t_spec.critic_size == t_spec.obs_size
    skipped: list[str] = []
    with torch.no_grad():
        for a, t_net in enumerate(target.nets):
            s_net = source.nets[min(a, len(source.nets) - 1)]
            s_params, t_params = dict(s_net.named_parameters()), dict(t_net.named_parameters())
            s_params |= dict(s_net.named_buffers())
            t_params |= dict(t_net.named_buffers())
            for name, t in t_params.items():
                s = s_params[name]
                if s.shape == t.shape:
                    t.copy_(s)
                elif name.startswith("critics.") and not local_critics:
                    skipped.append(name)
                elif name.split(".")[-2:] == ["1", "weight"]:   # a net's first Linear (after Flatten)
                    t.zero_()
                    for j, i in col_map:
                        t[:, j] = s[:, i]
                elif name.startswith("tactical.") and s.shape[1:] == t.shape[1:]:
                    head = int(name.split(".")[1])
                    src_rows = {n: i for i, n in enumerate(s_spec.tactical_names[head])}
                    for j, n in enumerate(t_spec.tactical_names[head]):
                        if n in src_rows:
                            t[j] = s[src_rows[n]]
                else:
                    raise BadInputError(f"cannot map {name} {tuple(s.shape)} onto {tuple(t.shape)}", "--init")
    return skipped


def as_tensor(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float32))


class TacticalPolicyPilot:
    """A saved policy flying a tactical env of the ``groups`` layout: ``(obs, mask, env?) -> (manoeuvre, group ids)``.

    What the recorder, ``eval tactical`` and ``first_episodes`` call. A hybrid policy sees the
    ``single`` mask (the groups' "none" entries dropped) and its one action is spread back into
    groups. ``deterministic`` flies the mean manoeuvre and the most likely tactical actions;
    otherwise it samples, as in training.
    """

    def __init__(self, model: TacticalActorCritic, layout: TacticalLayout, deterministic: bool = False,
                 seed: int = 0) -> None:
        self.model, self.layout, self.deterministic = model.eval(), layout, deterministic
        self.hybrid = len(model.spec.tactical_sizes) == 1
        expected = (layout.n_single,) if self.hybrid else layout.group_sizes
        if model.spec.tactical_sizes != expected:
            raise BadInputError(f"policy has tactical heads {model.spec.tactical_sizes}; this scenario needs "
                                f"{expected} (train it on this scenario, or start a new run from it with --init)")
        self.generator = torch.Generator().manual_seed(seed)

    @classmethod
    def load(cls, run: str | Path, layout: TacticalLayout, deterministic: bool = False, seed: int = 0
             ) -> TacticalPolicyPilot:
        return cls(load_policy(run)[0], layout, deterministic, seed)

    @torch.no_grad()
    def __call__(self, obs: np.ndarray, mask: np.ndarray, env: object = None) -> tuple[np.ndarray, np.ndarray]:
        B, A = obs.shape[:2]
        if obs.shape[-1] != self.model.spec.obs_size or A != self.model.spec.n_agents:
            raise BadInputError(f"policy expects {self.model.spec.n_agents} agent(s) with {self.model.spec.obs_size} "
                                f"observation entries; this env has {A} with {obs.shape[-1]}", "policy")
        m = self.layout.single_mask(mask) if self.hybrid else mask
        heads = self.model.heads(as_tensor(obs), torch.as_tensor(np.ascontiguousarray(m)))
        raw, tactical = heads.mode() if self.deterministic else heads.sample(self.generator)
        manoeuvre = raw.clamp(-1, 1).numpy().reshape(B, A, -1)
        tactical = tactical.numpy().reshape(B, A, -1)
        groups = self.layout.single_to_groups(tactical[..., 0]) if self.hybrid else tactical
        return manoeuvre, groups
