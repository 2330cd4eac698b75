"""Motion targets for the world model: the optical flow between logged frames.

A warp-based generator learns its flow only through the pixel loss, and on the
QuadRoom's fine texture that loss has a useful slope only within about a pixel of
the right motion, so the flow learns slowly (20 epochs of 8K samples: homography
error 0.30). The logged pair ``s_t -> s_t+1`` already shows the motion: DIS
optical flow (OpenCV, ~2 ms a 64x64 pair) gives it per pixel. Regressing the
generator's flow on it gives the motion a direct target; the pixel loss still
paints what a warp cannot show. The flow is only a training target: the model
predicts it from ``(s_t, a_t)`` alone.

The target has to be right where it is used, not only on keypoints. Against the
true flow of simulator flights (``bench/bench_flow_targets.py``: log poses ray cast
through the room, 800 pairs of the RQ3 recording), DIS's fast preset errs by 0.59 px
on average and its slope on the truth is only 0.47 / 0.61 (horizontal / vertical):
textureless and occluded pixels pull the field towards zero, and a model regressing
it learns too little motion. The medium preset without mean normalisation errs by
0.40 px (slope 0.63 / 0.72); keeping only the pixels whose forward and backward flows
agree within 0.5 px (92 % of them, ``with_confidence``) leaves 0.12 px and 0.93 / 0.82.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from mghdata.parallel import map_in_threads


class OpticalFlow:
    """Backward flow (pixels) of frame pairs: ``next(x) = current(x + flow(x))``, the way ``grid_sample`` warps.

    Computed on ``workers`` threads (OpenCV releases the GIL), one DIS instance per thread.
    """

    consistency_px: float = 0.5
    """Largest disagreement of the forward and backward flows at a pixel ``with_confidence`` trusts."""

    def __init__(self, workers: int = 2) -> None:
        self.workers = max(1, workers)
        self._local = threading.local()

    def _dis(self) -> cv2.DISOpticalFlow:
        if not hasattr(self._local, "dis"):
            dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
            dis.setFinestScale(0)  # full resolution: at 64x64 the coarser default misses half the motion
            dis.setUseMeanNormalization(False)  # the frames' brightness does not change between steps
            self._local.dis = dis
        return self._local.dis

    def __call__(self, current: np.ndarray, next_: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 pairs -> (N, 2, H, W) float32 flow in pixels (x, y)."""
        def run(rows: np.ndarray) -> list[np.ndarray]:
            dis = self._dis()
            return [dis.calc(cv2.cvtColor(next_[i], cv2.COLOR_RGB2GRAY),
                             cv2.cvtColor(current[i], cv2.COLOR_RGB2GRAY), None) for i in rows]

        return np.stack(map_in_threads(run, len(current), self.workers)).transpose(0, 3, 1, 2).astype(np.float32)

    def with_confidence(self, current: np.ndarray, next_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The backward flow and, per pixel, whether the forward flow leads back to it (N, H, W) bool.

        A pixel is trusted when ``backward(x) + forward(x + backward(x))`` is within ``consistency_px``:
        textureless, occluded and out-of-frame pixels fail the check.
        """
        backward, forward = self(current, next_), self(next_, current)
        h, w = backward.shape[-2:]
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        trusted = np.empty((len(backward), h, w), bool)
        for i, (b, f) in enumerate(zip(backward, forward)):
            back = cv2.remap(np.ascontiguousarray(f.transpose(1, 2, 0)), xs + b[0], ys + b[1], cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)  # the forward flow where each pixel came from
            trusted[i] = np.hypot(b[0] + back[..., 0], b[1] + back[..., 1]) < self.consistency_px
        return backward, trusted


def warp(current: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """``current`` (H, W, 3) moved by a backward ``flow`` (2, H, W) in pixels, as the generator warps."""
    h, w = current.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return cv2.remap(current, xs + flow[0], ys + flow[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
