"""What a trained GAN's discriminator judges: its score of real transitions whose next frame is moved.

Every logged pair of a world-model run's held-out episodes is shown to the run's discriminator
with its real next frame shifted sideways by a known amount (bilinear resampling, as the
generator's warp samples s_t). A discriminator that judges the motion scores the true frame
(shift 0) highest and falls off with the shift; one that judges the texture prefers whole-pixel
shifts, which move pixels without averaging neighbours, over half-pixel ones, which soften the
frame as every sub-pixel warp does, and its gradient pulls the generator's warp towards
whole-pixel motions. "whole - half" is the mean logit at +-1 px minus that at +-0.5 px.

Usage: python bench/bench_discriminator_shift.py --dataset DATA --world-model RUN [RUN ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import yaml

from _common import report
from mghdata.lerobot.transitions import load_transitions
from train.gan import low_pass, split_episodes
from train.world_model import Discriminator, WorldModel, images_to_tensor

SHIFTS = (-1.5, -1.25, -1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)


def shifted(frames: torch.Tensor, pixels: float) -> torch.Tensor:
    """Frames (B, 3, H, W) moved ``pixels`` to the left by bilinear resampling."""
    theta = torch.tensor([[1.0, 0.0, 2 * pixels / frames.shape[-1]], [0.0, 1.0, 0.0]]).expand(len(frames), 2, 3)
    grid = F.affine_grid(theta, list(frames.shape), align_corners=False)
    return F.grid_sample(frames, grid, mode="bilinear", padding_mode="border", align_corners=False)


@torch.no_grad()
def logits_by_shift(run: Path, dataset: str, pairs: int) -> dict[float, float]:
    """Mean discriminator logit of the run's held-out pairs at each of ``SHIFTS``."""
    config = yaml.safe_load((run / "config.yaml").read_text())
    model = WorldModel.load(run)
    D = Discriminator(model.arch)
    D.load_state_dict(torch.load(run / "checkpoints" / "trainer.pt", weights_only=True)["discriminator"])
    D.eval()
    data = load_transitions(dataset)
    _, rows = split_episodes(data, config["val_fraction"], config["seed"])
    b = data.batch(rows[:pairs])
    blur = config.get("disc_blur", 0.0)
    image, after = low_pass(images_to_tensor(b["image"]), blur), images_to_tensor(b["next_image"])
    state, next_state = (torch.from_numpy(model.normaliser.encode(b[k])).float() for k in ("state", "next_state"))
    action = torch.from_numpy(b["action"]).float()
    return {s: D(image, low_pass(shifted(after, s), blur), state, action, next_state).mean().item() for s in SHIFTS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True, help="the LeRobot dataset the runs were trained on")
    parser.add_argument("--world-model", nargs="+", required=True, type=Path, help="`train gan` run folders")
    parser.add_argument("--pairs", type=int, default=256, help="held-out pairs per run")
    args = parser.parse_args()
    torch.set_num_threads(2)
    scores = {run.name: logits_by_shift(run, args.dataset, args.pairs) for run in args.world_model}
    rows = [{"shift_px": s, **{name: by[s] for name, by in scores.items()}} for s in SHIFTS]
    rows.append({"shift_px": "whole - half",
                 **{name: float(np.mean([by[-1.0], by[1.0]]) - np.mean([by[-0.5], by[0.5]]))
                    for name, by in scores.items()}})
    report("discriminator_shift", rows, {"dataset": args.dataset, "pairs": args.pairs})


if __name__ == "__main__":
    main()
