"""Behaviour cloning of rule-based CGF logs (paper ``001_…`` §5.4): the start that PPO fine-tunes.

Reads the LeRobot view of a tactical log (``mghdata convert LOG.mcap --to lerobot``) and fits
the PPO actor (:class:`~train.tactical_policy.TacticalActorCritic`) to it: the manoeuvre head by
Gaussian likelihood with the policy's fixed std (which is a scaled squared error of the tanh
mean), each tactical head by cross-entropy over the *valid* actions only (the mask of the
logged step). ``four-worker`` heads imitate every group the rules chose in a step; ``hybrid``
must squeeze them into one action (fire before self before message), which is why the paper
clones with the four-worker layout (§4.3). Validation holds out whole engagements.

The run folder is :class:`train.run.Run`'s: a ``metrics.jsonl`` row per epoch, ``policy.safetensors`` the best
validation epoch's policy, ``checkpoints/trainer.pt`` the latest epoch's state for ``--resume``.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch

from mghdata.errors import BadInputError
from mghdata.lerobot.folder import LeRobotFolder
from mghdata.outputs import check_output
from mghdata.schema import Bounds, Device, PositiveFloat, PositiveInt, Seed, check_config
from mghdata.tactical.actions import TacticalLayout
from train.progress import episode_progress
from train.run import Run, torch_device
from train.tactical_policy import ALGOS, PolicySpec, TacticalActorCritic, as_tensor, save_policy

_REQUIRED = ("observation.state", "action", "action.tactical", "action.mask", "log_episode", "agent_index")


@dataclass(kw_only=True)
class BCConfig:
    dataset: str
    """LeRobot dataset converted from a tactical log (the rule-based F-16s)."""
    output: str
    heads: Literal[ALGOS] = "four-worker"
    """``four-worker`` (one head per tactical group, as the paper clones) or ``hybrid`` (one tactical head)."""
    epochs: PositiveInt = 30
    """Passes over the training engagements."""
    batch_size: PositiveInt = 512
    lr: PositiveFloat = 1e-3
    hidden: tuple[PositiveInt, ...] = (64, 64)
    std: PositiveFloat = 0.3
    val_fraction: Annotated[float, Bounds(0, 1, high_open=True)] = 0.1
    """Engagements held out for validation."""
    seed: Seed = 0
    """Seeds numpy and torch: the same seed trains the same run on the same machine."""
    device: Device = "cpu"
    """cpu, cuda or auto (the network is a small MLP: the CPU is usually as fast)."""
    threads: PositiveInt = 2

    def __post_init__(self) -> None:
        check_config(self)


@dataclass
class CloningData:
    """The state-action pairs of a tactical dataset (each episode's terminal frame dropped: it has no action)."""

    obs: np.ndarray
    manoeuvre: np.ndarray
    tactical: np.ndarray
    """(N, 3) group ids: self, fire, message."""
    mask: np.ndarray
    """(N, M) bool, the ``groups`` layout."""
    engagement: np.ndarray
    agent: np.ndarray
    layout: TacticalLayout
    obs_names: list[str]
    mask_names: list[str]
    scenario: str | None

    def __len__(self) -> int:
        return len(self.obs)


def load_cloning_data(root: str | Path) -> CloningData:
    folder = LeRobotFolder(root)
    missing = [k for k in _REQUIRED if k not in folder.features]
    if missing:
        raise BadInputError(f"is not a tactical dataset: lacks {', '.join(missing)} (convert a tactical log)",
                            folder.root)
    mask_names = list(folder.features["action.mask"]["names"])
    n_fire = sum(n.startswith("fire:") for n in mask_names) - 1
    n_msg = sum(n.startswith("message:") for n in mask_names) - 1
    layout = TacticalLayout(n_fire // 3, n_msg)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "man", "tac", "mask", "eng", "agent")}
    scenario = None
    for ep in folder.iter_episodes():
        a, n = ep.arrays, len(ep) - 1
        if n < 1:
            continue
        match = re.match(r"([^:\s]+):", ep.task or "")
        scenario = scenario or (match.group(1) if match else None)
        parts["obs"].append(a["observation.state"][:n].astype(np.float32))
        parts["man"].append(a["action"][:n].astype(np.float32))
        parts["tac"].append(a["action.tactical"][:n].astype(np.int64))
        parts["mask"].append(a["action.mask"][:n].astype(bool))
        parts["eng"].append(a["log_episode"][:n].reshape(n).astype(np.int64))
        parts["agent"].append(a["agent_index"][:n].reshape(n).astype(np.int64))
    if not parts["obs"]:
        raise BadInputError("has no episodes with actions", folder.root)
    c = {k: np.concatenate(v) for k, v in parts.items()}
    return CloningData(c["obs"], c["man"], c["tac"], c["mask"], c["eng"], c["agent"], layout,
                       list(folder.features["observation.state"]["names"]), mask_names, scenario)


def targets(data: CloningData, heads: str) -> tuple[np.ndarray, np.ndarray]:
    """Tactical targets (N, H) and flat masks (N, M) in the layout of ``heads``."""
    if heads == "hybrid":
        return data.layout.groups_to_single(data.tactical)[:, None], data.layout.single_mask(data.mask)
    return data.tactical, data.mask


def policy_spec(data: CloningData, cfg: BCConfig) -> PolicySpec:
    layout, names = data.layout, data.mask_names
    if cfg.heads == "hybrid":
        sizes, tactical_names = (layout.n_single,), (tuple(layout.action_names()),)
    else:
        a, b, _ = layout.group_sizes
        sizes, tactical_names = layout.group_sizes, (tuple(names[:a]), tuple(names[a:a + b]), tuple(names[a + b:]))
    return PolicySpec(obs_size=data.obs.shape[1], critic_size=data.obs.shape[1], action_dim=3, tactical_sizes=sizes,
                      n_critics=1 if cfg.heads == "hybrid" else 4, n_agents=int(data.agent.max()) + 1,
                      hidden=cfg.hidden, std=cfg.std, obs_names=tuple(data.obs_names), tactical_names=tactical_names,
                      extra={"scenario": data.scenario, "algo": cfg.heads, "critic": "local"})


def split_engagements(engagement: np.ndarray, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of training and validation, whole engagements apart (at least one held out if any)."""
    ids = np.unique(engagement)
    n_val = min(max(int(round(fraction * len(ids))), 1 if fraction > 0 else 0), len(ids) - 1)
    val_ids = np.random.default_rng(seed).choice(ids, n_val, replace=False)
    val = np.isin(engagement, val_ids)
    return np.flatnonzero(~val), np.flatnonzero(val)


def losses(model: TacticalActorCritic, obs: torch.Tensor, mask: torch.Tensor, manoeuvre: torch.Tensor,
           tactical: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """The BC loss of a batch (rows of one agent each) and its per-head accuracies."""
    heads = model.heads(obs[:, None], mask[:, None])
    std = heads.log_std.exp()
    man_loss = (((heads.mean - manoeuvre) / std) ** 2).sum(-1).mean() / 2
    total, stats = man_loss, {"manoeuvre_mse": ((heads.mean - manoeuvre) ** 2).mean().item()}
    for i, logits in enumerate(heads.logits):
        target = tactical[:, i]
        valid = logits.gather(-1, target[:, None])[:, 0] > -1e8      # logged action allowed by its own mask
        ce = torch.nn.functional.cross_entropy(logits[valid], target[valid]) if valid.any() else logits.sum() * 0
        total = total + ce
        pred = logits.argmax(-1)
        active = target > 0
        stats[f"head{i}_ce"] = ce.item()
        stats[f"head{i}_accuracy"] = (pred == target).float().mean().item()
        if active.any():   # the steps where the rules did something in this group (most are "none")
            stats[f"head{i}_active_accuracy"] = (pred[active] == target[active]).float().mean().item()
        stats[f"head{i}_masked_targets"] = int((~valid).sum())
    return total, stats


def train(cfg: BCConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Clone into ``cfg.output`` (or continue it with ``resume``, to ``cfg.epochs``); returns the run folder
    (``policy.safetensors`` is the best validation epoch)."""
    if not resume:
        check_output(cfg.output, overwrite)
    device = torch_device(cfg.device)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    data = load_cloning_data(cfg.dataset)
    tactical, mask = targets(data, cfg.heads)
    train_rows, val_rows = split_engagements(data.engagement, cfg.val_fraction, cfg.seed)
    model = TacticalActorCritic(policy_spec(data, cfg)).to(device)
    optimiser = torch.optim.Adam(model.actor_parameters(), lr=cfg.lr)
    T = {k: torch.as_tensor(v, device=device) for k, v in (("obs", data.obs), ("man", data.manoeuvre),
                                                           ("tac", tactical), ("mask", mask.astype(np.int8)))}
    rng = np.random.default_rng(cfg.seed)
    start, best, last, wall = 0, float("inf"), {}, 0.0
    with Run(cfg, overwrite=overwrite, resume=resume, inputs={"dataset": cfg.dataset},
             provenance={"scenario": data.scenario, "samples": len(data), "train_samples": int(len(train_rows)),
                         "val_samples": int(len(val_rows))}, budget="epochs") as run:
        if resume:
            state = run.load_trainer(device)
            run.restore(state, model=model, optimiser=optimiser)
            start, best, last, wall = int(state["epoch"]), float(state["best"]), dict(state["best_row"]), \
                float(state["wall_time_s"])
            rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"].cpu())
            run.rewind("epoch", start, step=start + 1)
        with episode_progress(cfg.epochs, "behaviour cloning", progress) as advance:
            advance(start)
            for epoch in range(start + 1, cfg.epochs + 1):
                row = _epoch(model, optimiser, T, rng.permutation(train_rows), val_rows, cfg.batch_size)
                row = {"epoch": epoch, **row}
                run.log(row)
                run.scalars(epoch, {("eval/" if k.startswith("val_") else "losses/") + k: x for k, x in row.items()
                                    if k != "epoch" and isinstance(x, float) and np.isfinite(x)})
                score = row.get("val_loss", row["train_loss"])
                if score < best:
                    best, last = score, row
                    save_policy(run.path / "policy.safetensors", model, stage="bc", algo=cfg.heads, epoch=epoch)
                run.save_trainer({"model": model.state_dict(), "optimiser": optimiser.state_dict(), "epoch": epoch,
                                  "best": best, "best_row": last, "rng": rng.bit_generator.state,
                                  "torch_rng": torch.get_rng_state(),
                                  "wall_time_s": wall + time.time() - run.started})
                advance()
        return run.finish({"samples": len(data), "epochs": cfg.epochs, "best_epoch": last.get("epoch"),
                           "wall_time_s": round(wall + time.time() - run.started, 1), "scenario": data.scenario,
                           "heads": cfg.heads, **{k: v for k, v in last.items() if k.startswith("val_")}})


def _epoch(model: TacticalActorCritic, optimiser: torch.optim.Optimizer, T: dict[str, torch.Tensor],
           order: np.ndarray, val_rows: np.ndarray, batch_size: int) -> dict:
    """One pass over the training rows in ``order``, then the validation figures; the epoch's metrics row."""
    model.train()
    device = T["obs"].device
    batches = [torch.as_tensor(order[i:i + batch_size], device=device) for i in range(0, len(order), batch_size)]
    total = 0.0
    for rows in batches:
        loss, _ = losses(model, T["obs"][rows], T["mask"][rows], T["man"][rows], T["tac"][rows])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        total += loss.item() / len(batches)
    row = {"train_loss": total}
    if len(val_rows):
        model.eval()
        with torch.no_grad():
            v = torch.as_tensor(val_rows, device=device)
            val_loss, val_stats = losses(model, T["obs"][v], T["mask"][v], T["man"][v], T["tac"][v])
        row |= {"val_loss": val_loss.item(), **{f"val_{k}": x for k, x in val_stats.items()}}
    return row


def predict(model: TacticalActorCritic, data: CloningData, heads: str) -> tuple[np.ndarray, np.ndarray]:
    """The most likely actions of a model on a dataset's rows: manoeuvre (N, 3), tactical (N, H)."""
    _, mask = targets(data, heads)
    with torch.no_grad():
        h = model.heads(as_tensor(data.obs)[:, None], torch.as_tensor(mask.astype(np.int8))[:, None])
        man, tac = h.mode()
    return man.numpy(), tac.numpy()
