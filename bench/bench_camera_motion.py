"""How well the world model's condition predicts the camera's true motion: the information floor of RQ3.

A simulator log holds the airframe's exact pose at every tick (``/vehicle/pose``'s source,
``/vehicle/state``'s position and attitude), which the LeRobot datasets leave out. From it
this measures, on held-out episodes, how far the camera's true motion over a step (its
rotation and its translation in the camera's own frame) lies from what an MLP predicts
from the generator's condition alone: the state (noisy IMU velocity and acceleration),
the action and the previous action. The residual, in pixels of a 64x64 frame (focal
length ~48 px; a translation's parallax at 1 m depth), is what no world model with these
inputs can know; the rest of a model's homography error is its own (depth, learning).

Usage: python bench/bench_camera_motion.py --log room.mcap [--steps 6000]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from bench_motion_inputs import fit_mlp

from _common import report
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_STATE
from mghdata.quadroom.room import rotation_from_rpy

FOCAL_PX = 48.0
"""Focal length of a 64x64 QuadRoom frame, pixels (the Tello's field of view)."""


def transitions(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episode, condition (state, action, previous action) and true camera motion (rotation vector,
    translation in the body frame at t) of every logged step."""
    ticks: dict[tuple[int, int], dict] = {}
    for message in FlightLogReader(path).messages([TOPIC_STATE, TOPIC_ACTION]):
        body = message.json()
        ticks.setdefault((body["episode"], body["step"]), {})[message.topic] = body
    episodes, conditions, motions = [], [], []
    for (episode, step), tick in sorted(ticks.items()):
        after, before = ticks.get((episode, step + 1), {}), ticks.get((episode, step - 1), {})
        if TOPIC_ACTION not in tick or TOPIC_STATE not in after or "attitude" not in tick[TOPIC_STATE]:
            continue
        now, then = tick[TOPIC_STATE], after[TOPIC_STATE]
        r0, r1 = rotation_from_rpy(*now["attitude"]), rotation_from_rpy(*then["attitude"])
        relative = r0.T @ r1
        rotation = 0.5 * np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0],
                                   relative[1, 0] - relative[0, 1]])
        translation = r0.T @ (np.asarray(then["position"]) - np.asarray(now["position"]))
        previous = before.get(TOPIC_ACTION, {}).get("values", [0.0] * len(tick[TOPIC_ACTION]["values"]))
        episodes.append(episode)
        conditions.append([*now["velocity"], *now["acceleration"], *tick[TOPIC_ACTION]["values"], *previous])
        motions.append([*rotation, *translation])
    if not conditions:
        raise SystemExit(f"error: {path}: no steps with a logged pose (a simulator recording is needed)")
    return np.array(episodes), np.array(conditions, np.float32), np.array(motions, np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--log", required=True, help="an MCAP recording of the simulator (record --source sim)")
    parser.add_argument("--steps", type=int, default=6000, help="MLP training steps (batch 256)")
    parser.add_argument("--test-every", type=int, default=5, help="every Nth episode is held out")
    args = parser.parse_args()
    torch.set_num_threads(2)
    episodes, x, y = transitions(args.log)
    test = np.isin(episodes, np.unique(episodes)[:: args.test_every])
    x_mean, x_std = x[~test].mean(0), x[~test].std(0) + 1e-3
    y_mean, y_std = y[~test].mean(0), y[~test].std(0) + 1e-9
    net = fit_mlp((x[~test] - x_mean) / x_std, (y[~test] - y_mean) / y_std, args.steps)
    with torch.no_grad():
        residual = net(torch.as_tensor((x - x_mean) / x_std)).numpy() * y_std + y_mean - y
    rows = []
    deviations = (("motion itself", y - y.mean(0)), ("training episodes", residual[~test]),
                  ("held-out episodes", residual[test]))
    for name, part in deviations:
        rms = np.sqrt((part ** 2).mean(0))
        rows.append({"rms of": name, "roll_px": float(FOCAL_PX * rms[0]), "pitch_px": float(FOCAL_PX * rms[1]),
                     "yaw_px": float(FOCAL_PX * rms[2]), "forward_px_at_1m": float(FOCAL_PX * rms[3]),
                     "left_px_at_1m": float(FOCAL_PX * rms[4]), "up_px_at_1m": float(FOCAL_PX * rms[5]),
                     "steps": int(len(part))})
    report("bench_camera_motion", rows, {"log": args.log, "focal_px": FOCAL_PX, "test_every": args.test_every})


if __name__ == "__main__":
    main()
