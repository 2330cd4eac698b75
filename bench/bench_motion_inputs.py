"""How much of a transition's image motion its inputs can predict: the RQ3 error's floor per input set.

A world model is scored on the motion it predicts (homography error, eval/homography.py),
and it sees only what it is given. This measures, on held-out pairs, the homography error
of warping s_t by an 8x8-cell flow that a small MLP predicts from each input set alone
(no frame), beside no motion at all and the pair's own DIS flow averaged to the same
cells (what a perfect 8x8 predictor would score). An input that lowers the MLP's error
carries motion the world model cannot otherwise know: in the QuadRoom, the previous
action does (the command latency runs the first 50 ms of each step on it, and the state
has no yaw rate).

Usage: python bench/bench_motion_inputs.py --dataset datasets/room-8k --val datasets/room-val [--pairs 500]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import torch

from _common import report
from eval.homography import HomographyScorer, summarise
from mghdata.lerobot.transitions import Transitions, load_transitions
from train.motion import OpticalFlow, warp

CELLS = 8


def previous(t: Transitions, values: np.ndarray) -> np.ndarray:
    """``values`` of the frame before each transition's s_t in its episode (zeros at an episode's start)."""
    i = t.index
    before = np.maximum(i - 1, 0)
    same = (i > 0) & (t.episode_index[before] == t.episode_index[i])
    return np.where(same[:, None], values[before], 0.0).astype(np.float32)


INPUTS = {
    "state, action": lambda t: [t.states[t.index], t.actions[t.index]],
    "state, action, previous action": lambda t: [t.states[t.index], t.actions[t.index], previous(t, t.actions)],
    "state, action, previous action and state": lambda t: [t.states[t.index], t.actions[t.index],
                                                            previous(t, t.actions), previous(t, t.states)],
}


def cells(flow: np.ndarray) -> np.ndarray:
    """(N, 2, H, W) per-pixel flow -> (N, 2 * CELLS * CELLS) cell means."""
    n, _, h, w = flow.shape
    return flow.reshape(n, 2, CELLS, h // CELLS, CELLS, w // CELLS).mean((3, 5)).reshape(n, -1)


def fit_mlp(x: np.ndarray, y: np.ndarray, steps: int, seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                              torch.nn.ReLU(), torch.nn.Linear(256, y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    xs, ys = torch.as_tensor(x), torch.as_tensor(y)
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        b = torch.randint(0, len(xs), (256,), generator=g)
        loss = torch.nn.functional.smooth_l1_loss(net(xs[b]), ys[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True, help="training transitions (LeRobot folder)")
    parser.add_argument("--val", required=True, help="held-out transitions (LeRobot folder)")
    parser.add_argument("--pairs", type=int, default=500)
    parser.add_argument("--steps", type=int, default=4000, help="MLP training steps (batch 256)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    train, val = load_transitions(args.dataset), load_transitions(args.val)
    rows = np.arange(min(args.pairs, len(val)))
    flow, scorer = OpticalFlow(2), HomographyScorer(workers=2)
    target = cells(flow(train.images[train.index], train.images[train.next_index]))
    current, real = val.images[val.index[rows]], val.images[val.next_index[rows]]
    val_cells = cells(flow(current, real))

    def scored(name: str, predicted: np.ndarray) -> dict:
        size = current.shape[1:3][::-1]
        flows = [cv2.resize(f.reshape(2, CELLS, CELLS).transpose(1, 2, 0), size).transpose(2, 0, 1) for f in predicted]
        s = summarise(scorer.score(current, real, np.stack([warp(c, f) for c, f in zip(current, flows)])))
        return {"flow from": name, "homography_error": s["error_mean"], "std": s["error_std"],
                "cell_l1_px": float(np.abs(predicted - val_cells).mean()), "pairs": s["scored"] + s["generated_failed"]}

    results = [scored("nothing (no motion)", np.zeros_like(val_cells))]
    for name, parts in INPUTS.items():
        x, xv = np.concatenate(parts(train), 1), np.concatenate(parts(val), 1)[rows]
        mean, std = x.mean(0), x.std(0) + 1e-3
        net = fit_mlp((x - mean) / std, target, args.steps)
        with torch.no_grad():
            results.append(scored(name, net(torch.as_tensor((xv - mean) / std)).numpy()))
    results.append(scored("the pair's own DIS flow (8x8 oracle)", val_cells))
    report("bench_motion_inputs", results, {"dataset": args.dataset, "val": args.val, "cells": CELLS})


if __name__ == "__main__":
    main()
