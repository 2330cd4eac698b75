"""World-model training throughput and homography evaluation speed at 64x64.

Training: samples/s of the GAN and MSE objectives on 2 threads (random data of the
real shapes), and the projected wall time of the paper's 20 epochs of 10K samples.
Homography: pairs/s on one and two threads, cold (SIFT on all three frames) and
warm (the real frames' features memoised, as when several models are scored on
one evaluation set).

Usage: python bench/bench_world_model.py
"""

from __future__ import annotations

import time

import numpy as np
import torch

from _common import report
from eval.homography import HomographyScorer
from mghdata.sim.room import CameraSpec, RoomRenderer, rotation_from_rpy
from train.gan import GanConfig, _update
from train.world_model import Architecture, Discriminator, Generator


def training_rate(model: str, batch: int = 64, steps: int = 8) -> dict:
    torch.manual_seed(0)
    arch = Architecture()
    G, D = Generator(arch), Discriminator(arch)
    opt_g, opt_d = torch.optim.Adam(G.parameters(), 2e-4), torch.optim.Adam(D.parameters(), 2e-4)
    b = {"image": torch.rand(batch, 3, 64, 64) * 2 - 1, "next_image": torch.rand(batch, 3, 64, 64) * 2 - 1,
         "state": torch.randn(batch, 6), "next_state": torch.randn(batch, 6), "action": torch.rand(batch, 4)}
    cfg = GanConfig(dataset="-", output="-", model=model)
    _update(cfg, G, D, opt_g, opt_d, b)
    start = time.perf_counter()
    for _ in range(steps):
        _update(cfg, G, D, opt_g, opt_d, b)
    rate = steps * batch / (time.perf_counter() - start)
    return {"what": f"train {model} (G {sum(p.numel() for p in G.parameters()) / 1e6:.2f} M, "
                    f"D {sum(p.numel() for p in D.parameters()) / 1e6:.2f} M params)",
            "per_s": rate, "paper_20x10K_min": 20 * 10_000 / rate / 60}


def homography_rate(workers: int, n: int = 200) -> list[dict]:
    rng = np.random.default_rng(0)
    renderer, camera = RoomRenderer(), CameraSpec(64, 64)
    frames = []
    for _ in range(3 * n):
        p = np.array([rng.uniform(0.5, 3.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.9)])
        frames.append(renderer.render(camera, p, rotation_from_rpy(0, 0, rng.uniform(-0.4, 0.4))))
    cur, real, gen = np.stack(frames[:n]), np.stack(frames[n:2 * n]), np.stack(frames[2 * n:])
    scorer = HomographyScorer(workers=workers)
    rows = []
    for label in ("cold", "warm"):
        start = time.perf_counter()
        scorer.score(cur, real, gen)
        rate = n / (time.perf_counter() - start)
        rows.append({"what": f"homography 64x64, {workers} thread(s), {label}", "per_s": rate,
                     "paper_20x10K_min": float("nan")})
    return rows


def main() -> None:
    torch.set_num_threads(2)
    rows = [training_rate("gan"), training_rate("mse")]
    for workers in (1, 2):
        rows += homography_rate(workers)
    report("bench_world_model", rows, {"targets": "20 epochs x 10K <= 15 min; >= 200 homography pairs/s"})


if __name__ == "__main__":
    main()
