"""``mghdata train gan``: fit the world model on logged transitions.

Objective (``--model gan``): hinge adversarial loss with spectral normalisation
on the discriminator, plus a regression term (pixel MSE on the next frame, MSE on
the next state) weighted by ``recon_weight``. On a few thousand samples a pure
GAN is unstable and mode-hops; the regression term anchors the generator to the
logged next frame. The generator warps s_t, so its frames are sharp by construction;
the discriminator judges whole transitions on low-passed frames (``disc_blur``),
where the resampling of a sub-pixel warp cannot give a generated frame away. Both
models also regress the generator's flow on the optical flow of the logged pair
(``flow_weight``, see ``train/motion.py``): the pixel loss alone teaches the
motion slowly. ``--model mse`` is the same generator trained by the
regression terms only: the paper's "naive" model.

The run folder is :class:`train.run.Run`'s (one ``metrics.jsonl`` row per epoch) with
``checkpoints/generator.safetensors`` (+ JSON sidecar: architecture, normaliser, provenance) and,
once ``eval.world_model.score_run`` has scored it (``mghdata train gan`` does), ``fidelity.json``:
homography error, PSNR and state error on the held-out episodes.

Speed: the discriminator judges real and generated transitions in one batch,
and its weights take no gradient from the generator's step; ``precision: bf16``
(or ``auto``) runs the convolutions in bfloat16 autocast where the processor
computes it natively, as on CPUs with AVX512-BF16/AMX.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
import torch.nn.functional as F
import yaml
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from mghdata.errors import BadInputError
from mghdata.lerobot.transitions import Transitions, load_transitions
from mghdata.outputs import check_output
from mghdata.schema import (
    Bounds,
    Device,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Probability,
    Seed,
    check_config,
)
from train.checkpoint import load_trainer
from train.motion import OpticalFlow
from train.run import Run, torch_device
from train.world_model import Architecture, Discriminator, Generator, Normaliser, WorldModel, images_to_tensor


@dataclass
class GanConfig:
    dataset: str
    """LeRobot dataset folder of QuadRoom transitions."""
    output: str
    """Run folder."""
    model: Literal["gan", "mse"] = "gan"
    """gan (adversarial + regression) or mse (regression only)."""
    epochs: PositiveInt = 20
    """Passes over the training transitions (the unit of --steps for this stage)."""
    batch_size: Annotated[int, Bounds(2)] = 64
    """Transitions per minibatch."""
    lr: PositiveFloat = 2e-4
    decay_after: Probability = 0.5
    """Fraction of the run after which the learning rate falls linearly to zero at its end (pix2pix's
    schedule); 1 keeps it constant."""
    camera_lr_scale: PositiveFloat = 20.0
    """The camera head's learning rate (and its focal lengths') over ``lr``: at ``lr`` the head settles early
    on a wrong pitch (a wrong depth explains a pair's flow almost as well) and never recovers."""
    recon_weight: NonNegativeFloat = 100.0
    """Weight of the regression term against the adversarial one (pix2pix uses 100)."""
    state_weight: NonNegativeFloat = 1.0
    flow_weight: NonNegativeFloat = 1.0
    """Weight of the flow term (smooth L1, pixels) against the logged pair's optical flow; 0 turns it off."""
    width: PositiveInt = 24
    disc_width: PositiveInt = 16
    """Channels of the discriminator's first level (see ``Architecture.disc_width``)."""
    disc_blur: NonNegativeFloat = 2.0
    """Standard deviation (pixels) of a Gaussian low-pass on the frames the discriminator sees (0: none): shown
    sharp frames it learns that a sub-pixel warp's resampling softens them, and pulls the warp to whole pixels
    (``bench/bench_discriminator_shift.py``)."""
    previous_action: bool = True
    """Condition the generator on a_t-1 as well as a_t (see ``Architecture.previous_action``): with the
    airframe's command latency the first 50 ms of a step fly the previous command; False gives the paper's inputs."""
    val_fraction: Annotated[float, Bounds(0, 1, low_open=True, high_open=True)] = 0.1
    """Episodes held out for the fidelity figures."""
    eval_pairs: PositiveInt = 256
    seed: Seed = 0
    """Seeds numpy and torch: the same seed trains the same run on the same machine."""
    device: Device = "auto"
    """auto (CUDA where present), cpu or cuda."""
    threads: PositiveInt = 2
    precision: Literal["auto", "bf16", "fp32"] = "auto"
    """fp32, bf16 (autocast; float32 weights, warp and losses) or auto: bf16 where the device computes it
    natively (AVX512-BF16/AMX CPUs, recent GPUs), else fp32."""
    extra: dict = field(default_factory=dict)

    def architecture(self, image_size: int = 64, action_dim: int = 4) -> Architecture:
        """The networks this configuration trains, for frames and actions of these sizes."""
        return Architecture(image_size=image_size, action_dim=action_dim, width=self.width,
                            disc_width=self.disc_width, previous_action=self.previous_action)

    def __post_init__(self) -> None:
        check_config(self)


def _autocast(precision: str, device: torch.device) -> torch.autocast:
    """The mixed-precision context of ``precision``; ``auto`` is bf16 only where it is native (emulated
    bf16 on a CPU without AVX512-BF16 is slower than float32)."""
    if precision == "auto":
        native = torch.cuda.is_bf16_supported() if device.type == "cuda" else torch.cpu._is_avx512_bf16_supported()
        precision = "bf16" if native else "fp32"
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def learning_rate(cfg: GanConfig, progress: float) -> float:
    """The learning rate at ``progress`` (0 to 1) through the run: ``cfg.lr``, then linearly to 0."""
    if progress <= cfg.decay_after:
        return cfg.lr
    return cfg.lr * (1 - progress) / (1 - cfg.decay_after)


def _set_lr(optimisers: tuple[torch.optim.Optimizer, ...], lr: float) -> None:
    for optimiser in optimisers:
        for group in optimiser.param_groups:
            group["lr"] = lr * group.get("lr_scale", 1.0)


def generator_optimiser(G: Generator, cfg: GanConfig) -> torch.optim.Adam:
    """Adam for the generator, its camera head (and focal lengths) at ``cfg.camera_lr_scale`` times the rate
    (at 1, one group over every parameter, as runs made before the option were trained)."""
    if cfg.camera_lr_scale == 1:
        return torch.optim.Adam(G.parameters(), lr=cfg.lr, betas=(0.5, 0.999))
    camera = [*G.camera_head.parameters(), G.log_focal]
    chosen = {id(p) for p in camera}
    rest = [p for p in G.parameters() if id(p) not in chosen]
    return torch.optim.Adam([{"params": rest, "lr_scale": 1.0},
                             {"params": camera, "lr_scale": cfg.camera_lr_scale}], lr=cfg.lr, betas=(0.5, 0.999))


def split_episodes(data: Transitions, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Transition rows of training and held-out episodes."""
    episodes = np.unique(data.episode_index)
    if len(episodes) < 2:
        raise BadInputError("needs at least two episodes (one is held out)", "dataset")
    held = np.random.default_rng(seed).permutation(episodes)[: max(1, round(val_fraction * len(episodes)))]
    is_val = np.isin(data.episode_index[data.index], held)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


class _Batches:
    """Transitions as normalised tensors, batch by batch, with the logged pairs' optical flow and where it is
    trusted when ``flow`` (computed the first time a transition is drawn, then kept)."""

    def __init__(self, data: Transitions, normaliser: Normaliser, device: torch.device, flow: bool = False) -> None:
        self.data, self.normaliser, self.device = data, normaliser, device
        self.optical_flow = OpticalFlow() if flow else None
        self._flows: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _flow(self, rows: np.ndarray, b: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        missing = [k for k, row in enumerate(rows) if int(row) not in self._flows]
        if missing:
            flows, trusted = self.optical_flow.with_confidence(b["image"][missing], b["next_image"][missing])
            for k, f, t in zip(missing, flows, trusted):
                self._flows[int(rows[k])] = f, t
        return tuple(np.stack(parts) for parts in zip(*(self._flows[int(row)] for row in rows)))

    def __call__(self, rows: np.ndarray) -> dict[str, torch.Tensor]:
        b = self.data.batch(rows)
        t = {"image": images_to_tensor(b["image"]), "next_image": images_to_tensor(b["next_image"]),
             "state": torch.from_numpy(self.normaliser.encode(b["state"])),
             "next_state": torch.from_numpy(self.normaliser.encode(b["next_state"])),
             "action": torch.from_numpy(b["action"]), "previous_action": torch.from_numpy(b["previous_action"])}
        if self.optical_flow is not None:
            flow, trusted = self._flow(rows, b)
            t["flow"], t["flow_trusted"] = torch.from_numpy(flow), torch.from_numpy(trusted)
        return {k: v.float().to(self.device) for k, v in t.items()}


def train(cfg: GanConfig, overwrite: bool = False, resume: bool = False, progress: bool = True) -> Path:
    """Train a world model into ``cfg.output`` (or continue it with ``resume``, to ``cfg.epochs``); returns the
    run folder."""
    if not resume:
        check_output(cfg.output, overwrite)  # before the dataset is read: fail fast
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    device = torch_device(cfg.device)

    data = load_transitions(cfg.dataset)
    train_rows, val_rows = split_episodes(data, cfg.val_fraction, cfg.seed)
    if len(train_rows) < cfg.batch_size:
        raise BadInputError(f"has {len(train_rows)} training transitions, fewer than a batch", cfg.dataset)
    size = data.images.shape[1]
    if size % 16 or data.images.shape[2] != size:
        raise BadInputError(f"has {data.images.shape[1]}x{data.images.shape[2]} images; the world model needs "
                            "square frames a multiple of 16 on a side (convert with --image-size 64)", cfg.dataset)
    arch = cfg.architecture(image_size=size, action_dim=data.actions.shape[1])
    normaliser = Normaliser.fit(data.states[data.index[train_rows]])
    G, D = Generator(arch).to(device), Discriminator(arch).to(device)
    opt_g = generator_optimiser(G, cfg)
    opt_d = torch.optim.Adam(D.parameters(), lr=cfg.lr, betas=(0.5, 0.999))
    with Run(cfg, overwrite=overwrite, resume=resume, inputs={"dataset": cfg.dataset},
             provenance={"architecture": asdict(arch), "train_transitions": int(len(train_rows)),
                         "val_transitions": int(len(val_rows))}, budget="epochs") as run:
        start_epoch, row = 0, {}
        if resume:
            state = run.load_trainer(device)
            run.restore(state, generator=G, discriminator=D, opt_g=opt_g, opt_d=opt_d)
            start_epoch, row = int(state.get("epoch", 0)), dict(state.get("metrics", {}))
            rng = np.random.default_rng([cfg.seed, start_epoch])
            run.rewind("epoch", start_epoch, step=start_epoch * (len(train_rows) // cfg.batch_size) + 1)
        sidecar_facts = {k: v for k, v in run.provenance.items() if k != "architecture"}
        batches = _Batches(data, normaliser, device, flow=cfg.flow_weight > 0)
        steps_per_epoch = len(train_rows) // cfg.batch_size
        step = start_epoch * steps_per_epoch
        model = WorldModel(G, normaliser, cfg.model, device)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                   TextColumn("{task.fields[status]}"))
        with Progress(*columns, disable=not progress) as bar:
            task = bar.add_task(f"training {cfg.model}", total=cfg.epochs * steps_per_epoch,
                                completed=step, status="")
            for epoch in range(start_epoch, cfg.epochs):
                G.train()
                D.train()
                started, sums = time.perf_counter(), {}
                order = rng.permutation(train_rows)
                for i in range(steps_per_epoch):
                    b = batches(order[i * cfg.batch_size:(i + 1) * cfg.batch_size])
                    _set_lr((opt_g, opt_d), learning_rate(cfg, step / (cfg.epochs * steps_per_epoch)))
                    losses = gan_update(cfg, G, D, opt_g, opt_d, b)
                    for k, v in losses.items():
                        sums[k] = sums.get(k, 0.0) + v
                    step += 1
                    if step % 20 == 0:
                        run.scalars(step, {f"losses/{k}": v for k, v in losses.items()})
                    bar.update(task, advance=1, status=f"recon {losses['recon']:.4f}")
                G.eval()
                seconds = time.perf_counter() - started
                val = _validation(G, batches, val_rows)
                row = {"epoch": epoch + 1, "step": step, "samples_per_s": steps_per_epoch * cfg.batch_size / seconds,
                       "lr": opt_g.param_groups[0]["lr"],
                       **{f"train_{k}": v / steps_per_epoch for k, v in sums.items()}, **val}
                run.log(row)
                run.scalars(step, {**{f"eval/{k}": v for k, v in val.items()},
                                   "charts/samples_per_s": row["samples_per_s"], "charts/learning_rate": row["lr"]})
                model.save(run.checkpoints / "generator.safetensors", {"epoch": epoch + 1, **sidecar_facts})
                run.save_trainer({"generator": G.state_dict(), "discriminator": D.state_dict(),
                                  "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(), "epoch": epoch + 1,
                                  "metrics": row})
        return run.finish({"model": cfg.model, "epochs": cfg.epochs, "steps": step,
                           "wall_time_s": round(time.time() - run.started, 1),
                           **{k: v for k, v in row.items() if k.startswith("val_")}})


def multiscale_mse(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pixel MSE at full, 1/2 and 1/4 resolution: the coarse terms still see motions of several
    pixels, where full-resolution texture gives the flow no useful gradient."""
    loss = F.mse_loss(a, b)
    for factor in (2, 4):
        loss = loss + F.mse_loss(F.avg_pool2d(a, factor), F.avg_pool2d(b, factor))
    return loss / 3


def low_pass(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """Frames (B, C, H, W) blurred by a separable Gaussian of ``sigma`` pixels (edges replicated)."""
    if sigma <= 0:
        return images
    radius = max(1, int(round(3 * sigma)))
    taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, device=images.device) / sigma) ** 2)
    taps = (taps / taps.sum()).to(images.dtype)
    channels = images.shape[1]
    x = F.pad(images, (radius, radius, radius, radius), mode="replicate")
    x = F.conv2d(x, taps.view(1, 1, 1, -1).expand(channels, 1, 1, -1), groups=channels)
    return F.conv2d(x, taps.view(1, 1, -1, 1).expand(channels, 1, -1, 1), groups=channels)


def gan_update(cfg: GanConfig, G: Generator, D: Discriminator, opt_g: torch.optim.Optimizer,
               opt_d: torch.optim.Optimizer, b: dict[str, torch.Tensor]) -> dict[str, float]:
    """One optimisation step of the chosen objective; returns the losses."""
    autocast = _autocast(cfg.precision, b["image"].device)
    with autocast:
        fake_image, fake_state, flow = G.predict_with_flow(b["image"], b["state"], b["action"],
                                                           previous_action=b["previous_action"])
    out: dict[str, float] = {}
    if cfg.model == "gan":
        with autocast:  # real and generated transitions in one batch
            image = low_pass(b["image"], cfg.disc_blur)
            logits = D(image.repeat(2, 1, 1, 1),
                       low_pass(torch.cat([b["next_image"], fake_image.detach()]), cfg.disc_blur),
                       b["state"].repeat(2, 1), b["action"].repeat(2, 1),
                       torch.cat([b["next_state"], fake_state.detach()])).float()
        real_logit, fake_logit = logits.chunk(2)
        d_loss = F.relu(1 - real_logit).mean() + F.relu(1 + fake_logit).mean()
        opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        opt_d.step()
        D.requires_grad_(False)  # the generator's step needs D's gradient to its input only
        with autocast:
            adversarial = -D(image, low_pass(fake_image, cfg.disc_blur), b["state"], b["action"],
                             fake_state).float().mean()
        D.requires_grad_(True)
        out.update(d=d_loss.item(), d_real=real_logit.mean().item(), d_fake=fake_logit.mean().item(),
                   adversarial=adversarial.item())
    else:
        adversarial = torch.zeros((), device=fake_image.device)
    recon = multiscale_mse(fake_image, b["next_image"])
    state = F.mse_loss(fake_state, b["next_state"])
    g_loss = adversarial + cfg.recon_weight * recon + cfg.state_weight * state
    if "flow" in b:
        per_pixel = F.smooth_l1_loss(flow, b["flow"], reduction="none").mean(1)
        flow_loss = (per_pixel * b["flow_trusted"]).sum() / b["flow_trusted"].sum().clamp(min=1)
        g_loss = g_loss + cfg.flow_weight * flow_loss
        out["flow"] = flow_loss.item()
    opt_g.zero_grad(set_to_none=True)
    g_loss.backward()
    opt_g.step()
    out.update(recon=recon.item(), state=state.item(), g=g_loss.item())
    return out


@torch.no_grad()
def _validation(G: Generator, batches: _Batches, rows: np.ndarray, limit: int = 512) -> dict[str, float]:
    b = batches(rows[:limit])
    z = torch.zeros(len(rows[:limit]), G.arch.noise_dim, device=b["image"].device)
    image, state = G(b["image"], b["state"], b["action"], z, b["previous_action"])
    mse = F.mse_loss(image, b["next_image"]).item()
    return {"val_recon": mse, "val_state": F.mse_loss(state, b["next_state"]).item(),
            "val_psnr": float(10 * np.log10(4.0 / max(mse, 1e-8)))}


class OnlineGan:
    """Go on training a world-model run's generator and discriminator on new real data (MGH, Algorithm 2
    lines 18-22), with the objective, optimiser state and settings the run was trained with."""

    def __init__(self, run: str | Path, model: WorldModel) -> None:
        run = Path(run)
        trainer = run / "checkpoints" / "trainer.pt"
        if not trainer.exists():
            raise BadInputError("has no checkpoints/trainer.pt, so its GAN cannot be updated online "
                                "(pass a `train gan` run folder, or --gan-updates 0)", run)
        try:
            saved = yaml.safe_load((run / "config.yaml").read_text())
            known = {"camera_lr_scale": 1.0, "disc_blur": 0.0,  # as runs made before the options trained
                     **{k: saved[k] for k in GanConfig.__dataclass_fields__ if k in saved}}
            self.cfg = GanConfig(**known)
            state = load_trainer(trainer, model.device)
            self.model = model
            self.D = Discriminator(model.arch).to(model.device)
            self.D.load_state_dict(state["discriminator"])
            self.opt_g = generator_optimiser(model.generator, self.cfg)
            self.opt_d = torch.optim.Adam(self.D.parameters(), lr=self.cfg.lr, betas=(0.5, 0.999))
            self.opt_g.load_state_dict(state["opt_g"])
            self.opt_d.load_state_dict(state["opt_d"])
            _set_lr((self.opt_g, self.opt_d), self.cfg.lr)  # a decayed run ends at 0; new data gets the full rate
        except (OSError, KeyError, TypeError, ValueError, RuntimeError, yaml.YAMLError) as exc:
            raise BadInputError(f"cannot resume its GAN training ({str(exc).splitlines()[0][:160]})", run) from None

    def update(self, data: Transitions, rows: np.ndarray) -> dict[str, float]:
        """One step on the transitions ``rows`` of ``data``; the generator is back in eval mode after."""
        G = self.model.generator
        G.train()
        self.D.train()
        losses = gan_update(self.cfg, G, self.D, self.opt_g, self.opt_d,
                            _Batches(data, self.model.normaliser, self.model.device,
                                     flow=self.cfg.flow_weight > 0)(rows))
        G.eval()
        return losses
