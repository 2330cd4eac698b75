"""World-model training throughput and homography evaluation speed at 64x64.

Training: samples/s of the GAN and MSE objectives on 2 threads (random data of the
real shapes, flow term included), in float32 and in bfloat16 autocast (``auto``
picks it on CPUs with AVX512-BF16), and the projected wall time of the paper's 20
epochs of 10K samples. The flow targets (DIS optical flow of each logged pair,
computed once per sample in the first epoch) are timed on their own.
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
from mghdata.quadroom.room import CameraSpec, RoomRenderer, rotation_from_rpy
from train.gan import GanConfig, gan_update, generator_optimiser
from train.motion import OpticalFlow
from train.world_model import Discriminator, Generator, images_to_tensor


def training_rate(model: str, precision: str, batch: int = 64, seconds: float = 10.0) -> dict:
    torch.manual_seed(0)
    cfg = GanConfig(dataset="-", output="-", model=model, precision=precision)
    arch = cfg.architecture()  # as `train gan` builds it
    G, D = Generator(arch), Discriminator(arch)
    opt_g, opt_d = generator_optimiser(G, cfg), torch.optim.Adam(D.parameters(), 2e-4)
    frames = np.random.default_rng(0).integers(0, 256, (2, batch, 64, 64, 3), dtype=np.uint8)
    b = {"image": images_to_tensor(frames[0]), "next_image": images_to_tensor(frames[1]),  # as training lays them out
         "state": torch.randn(batch, 6), "next_state": torch.randn(batch, 6), "action": torch.rand(batch, 4),
         "previous_action": torch.rand(batch, 4),
         "flow": torch.randn(batch, 2, 64, 64), "flow_trusted": torch.ones(batch, 64, 64)}
    gan_update(cfg, G, D, opt_g, opt_d, b)
    start, steps = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:  # by time, not steps: this VM's speed drifts by the minute
        gan_update(cfg, G, D, opt_g, opt_d, b)
        steps += 1
    rate = steps * batch / (time.perf_counter() - start)
    return {"what": f"train {model} {precision} (G {sum(p.numel() for p in G.parameters()) / 1e6:.2f} M, "
                    f"D {sum(p.numel() for p in D.parameters()) / 1e6:.2f} M params)",
            "per_s": rate, "paper_20x10K_min": 20 * 10_000 / rate / 60}


def room_frames(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    renderer, camera = RoomRenderer(), CameraSpec(64, 64)
    frames = []
    for _ in range(n):
        p = np.array([rng.uniform(0.5, 3.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.9)])
        frames.append(renderer.render(camera, p, rotation_from_rpy(0, 0, rng.uniform(-0.4, 0.4))))
    return np.stack(frames)


def flow_rate(workers: int, n: int = 200) -> dict:
    frames = room_frames(2 * n)
    start = time.perf_counter()
    OpticalFlow(workers).with_confidence(frames[:n], frames[n:])  # as training computes them
    return {"what": f"flow targets 64x64, {workers} thread(s)", "per_s": n / (time.perf_counter() - start),
            "paper_20x10K_min": float("nan")}


def homography_rate(workers: int, n: int = 200) -> list[dict]:
    frames = room_frames(3 * n)
    cur, real, gen = frames[:n], frames[n:2 * n], frames[2 * n:]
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
    rows = [training_rate(model, precision) for model in ("gan", "mse") for precision in ("fp32", "bf16")]
    for workers in (1, 2):
        rows += [flow_rate(workers), *homography_rate(workers)]
    report("bench_world_model", rows, {"targets": "20 epochs x 10K <= 15 min; >= 200 homography pairs/s"})


if __name__ == "__main__":
    main()
