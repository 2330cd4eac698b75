"""How right the world model's optical-flow targets are: DIS flow against the true flow of simulator flights.

A simulator log holds every frame (as recorded, JPEG included) and the airframe's exact pose
at that tick; ``RoomRenderer.backward_flow`` turns two poses into the true flow between the
frames. For logged pairs this compares the true flow with the flow targets ``train gan``
regresses (``train/motion.py``): the previous one (DIS fast preset, every pixel) and today's
(DIS medium preset without mean normalisation, only the pixels whose forward and backward flows
agree). Figures: the mean error, how much of each pair's mean motion the target recovers
(the slope of target on truth: below 1 teaches a model too little motion), and the homography
error of the frame warped by the target (the true flow's own warp is the floor).

Usage: python bench/bench_flow_targets.py --log room.mcap [--pairs 800]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from _common import report
from eval.homography import HomographyScorer, summarise
from mghdata.log.reader import FlightLogReader, decode_image
from mghdata.log.schemas import TOPIC_CAMERA, TOPIC_STATE
from mghdata.quadroom.room import CameraSpec, RoomRenderer, rotation_from_rpy
from train.motion import OpticalFlow, warp

INNER = (slice(None), slice(8, -8), slice(8, -8))
"""Pixels at least 8 from the border: the true flow at the border points outside the earlier frame."""


class PreviousTarget(OpticalFlow):
    """The flow target of world-model formats 1-6: DIS's fast preset with its default mean normalisation."""

    def _dis(self) -> cv2.DISOpticalFlow:
        if not hasattr(self._local, "dis"):
            self._local.dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
            self._local.dis.setFinestScale(0)
        return self._local.dis


def dataset_frame(jpeg: bytes, camera: CameraSpec) -> np.ndarray:
    """A logged frame as ``convert`` makes a dataset's frames."""
    return cv2.resize(decode_image(jpeg), (camera.width, camera.height), interpolation=cv2.INTER_AREA)


def logged_pairs(path: str, pairs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``pairs`` consecutive (frame, next frame) pairs spread over the log, and their true flows."""
    ticks, latest = {}, None
    for message in FlightLogReader(path).messages([TOPIC_CAMERA, TOPIC_STATE]):
        if message.topic == TOPIC_CAMERA:
            latest = message.image_bytes()
            continue
        body = message.json()
        if latest is not None and "position" in body and "attitude" in body:
            pose = (np.array(body["position"]), rotation_from_rpy(*body["attitude"]))
            ticks[body["episode"], body["step"]] = latest, pose
    keys = [k for k in sorted(ticks) if (k[0], k[1] + 1) in ticks]
    if not keys:
        raise SystemExit(f"error: {path}: no consecutive frames with a logged pose (a simulator recording is needed)")
    keys = [keys[i] for i in np.linspace(0, len(keys) - 1, min(pairs, len(keys))).astype(int)]
    renderer, camera = RoomRenderer(), CameraSpec(64, 64)
    current, after, flows = [], [], []
    for episode, step in keys:
        (jpeg_now, pose_now), (jpeg_after, pose_after) = ticks[episode, step], ticks[episode, step + 1]
        current.append(dataset_frame(jpeg_now, camera))
        after.append(dataset_frame(jpeg_after, camera))
        flows.append(renderer.backward_flow(camera, pose_now, pose_after))
    return np.stack(current), np.stack(after), np.stack(flows).astype(np.float32)


def compare(name: str, flow: np.ndarray, trusted: np.ndarray, true: np.ndarray, current: np.ndarray,
            after: np.ndarray, scorer: HomographyScorer) -> dict:
    inner = trusted[INNER]
    error = np.hypot(*(flow - true).transpose(1, 0, 2, 3))[INNER][inner]
    mean_true = np.stack([t[:, m].mean(1) for t, m in zip(true[:, :, 8:-8, 8:-8], inner)])
    mean_target = np.stack([f[:, m].mean(1) for f, m in zip(flow[:, :, 8:-8, 8:-8], inner)])
    slope = (mean_target * mean_true).sum(0) / (mean_true ** 2).sum(0)
    warped = np.stack([warp(c, f) for c, f in zip(current, flow)])
    score = summarise(scorer.score(current, after, warped))
    return {"flow": name, "pixels_used": float(inner.mean()), "error_px": float(error.mean()),
            "error_p90_px": float(np.percentile(error, 90)), "motion_recovered_x": float(slope[0]),
            "motion_recovered_y": float(slope[1]), "warp_homography_error": score["error_mean"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--log", required=True, help="an MCAP recording of the simulator (record --source sim)")
    parser.add_argument("--pairs", type=int, default=800)
    args = parser.parse_args()
    current, after, true = logged_pairs(args.log, args.pairs)
    scorer, every = HomographyScorer(workers=2), np.ones((len(true), 64, 64), bool)
    previous = PreviousTarget(2)(current, after)
    flow, trusted = OpticalFlow(2).with_confidence(current, after)
    rows = [compare("true flow (the floor)", true, every, true, current, after, scorer),
            compare("previous target: DIS fast, all pixels", previous, every, true, current, after, scorer),
            compare("DIS medium, all pixels", flow, every, true, current, after, scorer),
            compare("target: DIS medium, trusted pixels", flow, trusted, true, current, after, scorer)]
    mean_motion = float(np.hypot(*true.transpose(1, 0, 2, 3))[INNER].mean())
    report("bench_flow_targets", rows, {"log": args.log, "pairs": len(true), "mean_true_motion_px": mean_motion,
                                        "consistency_px": OpticalFlow.consistency_px})


if __name__ == "__main__":
    main()
