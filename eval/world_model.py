"""``mghdata eval homography``: a world model's fidelity on held-out transitions, and the RQ3 study.

Figures: homography error (mean ± std, every pair accounted for), PSNR, SSIM,
state error, the same with the action zeroed (the model must do worse without
it), and multi-step drift: the model rolled out open-loop on the logged actions,
error against the logged frames by horizon. Two references on the same pairs
put the error on a scale: ``no_motion`` predicts ŝ_t+1 = s_t, and
``optical_flow_warp`` warps s_t by the optical flow of the logged pair itself
(what a warp-based model could reach if it knew the motion exactly).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import yaml

from eval.homography import HomographyConfig, HomographyScorer, summarise
from eval.world_model_report import write_report
from mghdata.errors import BadInputError
from mghdata.lerobot.transitions import Transitions, load_transitions
from mghdata.outputs import check_output, staged_output
from train.gan import GanConfig, split_episodes
from train.world_model import WorldModel


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM of two uint8 RGB frames (Wang et al. 2004, Gaussian window 7, sigma 1.5)."""
    x, y = a.astype(np.float64), b.astype(np.float64)
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    def blur(image: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(image, (7, 7), 1.5)

    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
    return float(np.mean(((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))))


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b) ** 2)
    return float(10 * np.log10(255**2 / max(mse, 1e-10)))


def _pairs(data: Transitions, pairs: int, seed: int, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The candidate transitions and the ``pairs`` drawn from them for scoring."""
    candidates = np.arange(len(data)) if rows is None else np.asarray(rows)
    return candidates, np.random.default_rng(seed).permutation(candidates)[:pairs]


def references(data: Transitions, pairs: int = 500, seed: int = 0, scorer: HomographyScorer | None = None,
               rows: np.ndarray | None = None) -> dict:
    """Homography error of "nothing moves" and of warping by the logged pair's own optical flow."""
    from train.motion import OpticalFlow, warp

    scorer = scorer or HomographyScorer()
    b = data.batch(_pairs(data, pairs, seed, rows)[1])
    flows = OpticalFlow()(b["image"], b["next_image"])
    predictions = {"no_motion": b["image"],
                   "optical_flow_warp": np.stack([warp(i, f) for i, f in zip(b["image"], flows)])}
    return {name: {k: v for k, v in summarise(scorer.score(b["image"], b["next_image"], p), scorer.cfg).items()
                   if k != "config"} for name, p in predictions.items()}


def evaluate(model: WorldModel, data: Transitions, pairs: int = 500, horizon: int = 5, seed: int = 0,
             scorer: HomographyScorer | None = None, rows: np.ndarray | None = None) -> dict:
    """Every figure of one model on ``data`` (or on its transitions ``rows``); also example frames."""
    scorer = scorer or HomographyScorer()
    candidates, rows = _pairs(data, pairs, seed, rows)
    b = data.batch(rows)
    figures: dict = {"model": model.kind, "pairs": int(len(rows))}
    examples = {}
    ablated = {"action": np.zeros_like(b["action"]), "previous_action": np.zeros_like(b["previous_action"])}
    for name, inputs in (("", b), ("action_zeroed_", ablated)):  # ablated: every action input zeroed
        images, states = model.predict(b["image"], b["state"], inputs["action"], seed=seed,
                                       previous_actions=inputs["previous_action"])
        h = summarise(scorer.score(b["image"], b["next_image"], images), scorer.cfg)
        figures[f"{name}homography"] = h
        figures[f"{name}homography_error"] = h["error_mean"]
        figures[f"{name}psnr"] = float(np.mean([psnr(p, r) for p, r in zip(images, b["next_image"])]))
        figures[f"{name}ssim"] = float(np.mean([ssim(p, r) for p, r in zip(images, b["next_image"])]))
        figures[f"{name}state_rmse"] = float(np.sqrt(np.mean((states - b["next_state"]) ** 2)))
        if not name:
            examples = {"current": b["image"][:6], "real": b["next_image"][:6], "generated": images[:6]}
    figures["drift"] = rollout_drift(model, data, horizon, seed, candidates)
    return {"figures": figures, "examples": examples}


def rollout_drift(model: WorldModel, data: Transitions, horizon: int, seed: int = 0,
                  rows: np.ndarray | None = None, starts: int = 128) -> list[dict]:
    """Open-loop rollouts on logged actions from ``rows``: PSNR and state error against the log, by step."""
    frame_of = {f: i for i, f in enumerate(data.index)}  # transition row of each start frame
    chains = []
    candidates = np.arange(len(data)) if rows is None else rows
    for row in np.random.default_rng(seed).permutation(candidates):
        chain, frame = [], int(data.index[row])
        while len(chain) < horizon and frame in frame_of:
            chain.append(frame_of[frame])
            frame = int(data.next_index[frame_of[frame]])
        if len(chain) == horizon:
            chains.append(chain)
        if len(chains) == starts:
            break
    if not chains:
        return []
    chains = np.array(chains)
    first = data.batch(chains[:, 0])
    images, states = first["image"], first["state"]
    out = []
    for step in range(horizon):
        logged = data.batch(chains[:, step])
        images, states = model.predict(images, states, logged["action"], seed=seed + step,
                                       previous_actions=logged["previous_action"])
        out.append({"horizon": step + 1,
                    "psnr": float(np.mean([psnr(p, r) for p, r in zip(images, logged["next_image"])])),
                    "state_rmse": float(np.sqrt(np.mean((states - logged["next_state"]) ** 2)))})
    return out


def _check_frames(model: WorldModel, data: Transitions, model_path: str | Path, dataset: str | Path) -> None:
    size = model.arch.image_size
    if data.images.shape[1:3] != (size, size):
        h, w = data.images.shape[1:3]
        raise BadInputError(f"has {h}x{w} frames but the world model {model_path} predicts {size}x{size}", dataset)


def eval_homography(world_models: list[str | Path], dataset: str | Path, out: str | Path, pairs: int = 500,
                    horizon: int = 5, cfg: HomographyConfig | None = None, overwrite: bool = False) -> dict:
    """Evaluate one or more world models on one dataset; writes report.html (and frames.png) and metrics.json."""
    out = check_output(out, overwrite, inputs=[*world_models, dataset])  # before the evaluation, not after it
    data = load_transitions(dataset)
    scorer = HomographyScorer(cfg or HomographyConfig())
    results = {}
    for path in world_models:
        model = WorldModel.load(path)
        _check_frames(model, data, path, dataset)
        results[str(path)] = evaluate(model, data, pairs, horizon, scorer=scorer)
    metrics = {"dataset": str(dataset), "homography_config": asdict(scorer.cfg),
               "references": references(data, pairs, scorer=scorer),
               "models": {k: v["figures"] for k, v in results.items()}}
    with staged_output(out, overwrite, inputs=[*world_models, dataset]) as staging:
        staging.mkdir(parents=True)
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2))
        write_report(staging, "World-model fidelity", metrics, {k: v["examples"] for k, v in results.items()})
    return metrics


def score_run(run: str | Path) -> dict:
    """Score a ``train gan`` run on its own held-out episodes; the figures go into ``fidelity.json`` (written
    last: it marks the run finished) and the generator's sidecar, so the model carries its fidelity."""
    run = Path(run)
    try:
        saved = yaml.safe_load((run / "config.yaml").read_text())
        cfg = GanConfig(**{k: saved[k] for k in GanConfig.__dataclass_fields__ if k in saved})
    except (OSError, TypeError, yaml.YAMLError) as exc:
        raise BadInputError(f"is not a `train gan` run ({exc.__class__.__name__})", run) from None
    data = load_transitions(cfg.dataset)
    _, val_rows = split_episodes(data, cfg.val_fraction, cfg.seed)
    model = WorldModel.load(run)
    figures = evaluate(model, data, pairs=cfg.eval_pairs, seed=cfg.seed, rows=val_rows)["figures"]
    sidecar = run / "checkpoints" / "generator.json"
    meta = json.loads(sidecar.read_text())
    meta["fidelity"] = {k: v for k, v in figures.items() if not isinstance(v, dict | list)}
    sidecar.write_text(json.dumps(meta, indent=2))
    (run / "fidelity.json").write_text(json.dumps(figures, indent=2))
    return figures
