"""Homography similarity of a world model's predictions (the paper's RQ3, §5.3.3).

For a transition ``s_t -> s_t+1`` and the model's ``s_t -> ŝ_t+1``, SIFT keypoints
are matched and a RANSAC homography is fitted for each pair: ``H_real`` and
``H_gen``. The keypoints of ``s_t`` that support ``H_real`` are sent through both
homographies; the reprojection error of keypoint i is the distance between its
two images, normalised by the threshold τ and capped at 1:

    E = (1/N) Σ_i min(||H_gen p_i − H_real p_i|| / τ, 1),   similarity S = 1 − E.

Like the paper's figures, we report E (0 = the model moves the image exactly as
the world does, 1 = unrelated). RANSAC fits 4–6 matches exactly, so a pair is
only scored when its homography has at least ``min_inliers`` inliers; a real pair
below that is *unscorable* (counted, left out of the mean), a generated pair
below it *failed* (counted, scored 1). Frames can be upscaled first: SIFT finds
~5x more keypoints on a 64x64 frame upscaled 4x.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import asdict, dataclass
from typing import Annotated

import cv2
import numpy as np

from mghdata.parallel import map_in_threads
from mghdata.schema import Bounds, PositiveFloat, check_config


@dataclass(frozen=True)
class HomographyConfig:
    tau: PositiveFloat = 3.0
    """Reprojection error (pixels of the original frame) that counts as completely wrong."""
    min_inliers: Annotated[int, Bounds(4)] = 10
    """Inliers a homography needs before it means anything (RANSAC fits 4-6 matches exactly)."""
    upscale: Annotated[int, Bounds(1, 16)] = 1
    """Upscale frames by this factor (bicubic) before SIFT: 2 or 4 help where SIFT finds too few
    keypoints at 64x64 (real footage with less texture); 1 suits the QuadRoom."""
    ratio: Annotated[float, Bounds(0, 1, low_open=True)] = 0.75
    """Lowe's ratio test for matches."""
    ransac_threshold: PositiveFloat = 3.0
    """RANSAC inlier threshold in pixels of the original frame."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class PairScore:
    error: float | None
    """E in [0, 1], or None when the real pair is unscorable."""
    status: str
    """``scored``, ``generated_failed`` (scored 1) or ``real_unscorable`` (no score)."""
    inliers_real: int
    inliers_generated: int


class _Sift:
    """Keypoints and descriptors; one SIFT instance per thread (OpenCV objects are not shared)."""

    def __init__(self, cfg: HomographyConfig) -> None:
        self.cfg = cfg
        self.sift = cv2.SIFT_create()
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)

    def features(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.cfg.upscale > 1:
            gray = cv2.resize(gray, None, fx=self.cfg.upscale, fy=self.cfg.upscale, interpolation=cv2.INTER_CUBIC)
        keypoints, descriptors = self.sift.detectAndCompute(gray, None)
        points = np.array([k.pt for k in keypoints], np.float32).reshape(-1, 2) / self.cfg.upscale
        return points, descriptors

    def homography(self, a: tuple, b: tuple) -> tuple[np.ndarray | None, np.ndarray]:
        """H from a to b and the a-points that support it (inliers)."""
        (pa, da), (pb, db) = a, b
        if da is None or db is None or len(pa) < 2 or len(pb) < 2:
            return None, np.empty((0, 2), np.float32)
        good = [m for m, n in (p for p in self.matcher.knnMatch(da, db, k=2) if len(p) == 2)
                if m.distance < self.cfg.ratio * n.distance]
        if len(good) < max(4, self.cfg.min_inliers):
            return None, np.empty((0, 2), np.float32)
        src = pa[[m.queryIdx for m in good]]
        dst = pb[[m.trainIdx for m in good]]
        H, mask = cv2.findHomography(src, dst, cv2.RANSAC, self.cfg.ransac_threshold)
        if H is None:
            return None, np.empty((0, 2), np.float32)
        inliers = src[mask.ravel().astype(bool)]
        return (H, inliers) if len(inliers) >= self.cfg.min_inliers else (None, inliers)


def _transform(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(points.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)


def score_pair(current: np.ndarray, real_next: np.ndarray, generated_next: np.ndarray,
               cfg: HomographyConfig = HomographyConfig()) -> PairScore:
    """E for one transition (RGB uint8 frames of one size)."""
    sift = _Sift(cfg)
    return _score(sift, sift.features(current), sift.features(real_next), sift.features(generated_next), cfg)


def _score(sift: _Sift, f_current: tuple, f_real: tuple, f_generated: tuple, cfg: HomographyConfig) -> PairScore:
    H_real, support = sift.homography(f_current, f_real)
    if H_real is None:
        return PairScore(None, "real_unscorable", len(support), 0)
    H_gen, gen_support = sift.homography(f_current, f_generated)
    if H_gen is None:
        return PairScore(1.0, "generated_failed", len(support), len(gen_support))
    distance = np.linalg.norm(_transform(H_gen, support) - _transform(H_real, support), axis=1)
    error = float(np.mean(np.minimum(distance / cfg.tau, 1.0)))
    return PairScore(error, "scored", len(support), len(gen_support))


class HomographyScorer:
    """Scores batches of pairs on ``workers`` threads (SIFT releases the GIL).

    Features of the real frames are memoised by content, so scoring several
    models (or sizes) on one evaluation set runs SIFT on the real frames once.
    """

    def __init__(self, cfg: HomographyConfig = HomographyConfig(), workers: int = 2, cache_size: int = 20_000) -> None:
        self.cfg = cfg
        self.workers = max(1, workers)
        self.cache_size = cache_size
        self._local = threading.local()
        self._features: dict[bytes, tuple] = {}

    def _sift(self) -> _Sift:
        if not hasattr(self._local, "sift"):
            self._local.sift = _Sift(self.cfg)
        return self._local.sift

    def _cached(self, frame: np.ndarray) -> tuple:
        key = hashlib.blake2b(frame.tobytes(), digest_size=16).digest()
        if key not in self._features:
            if len(self._features) >= self.cache_size:
                self._features.clear()
            self._features[key] = self._sift().features(frame)
        return self._features[key]

    def score(self, current: np.ndarray, real_next: np.ndarray, generated_next: np.ndarray) -> list[PairScore]:
        """E of each pair of (N, H, W, 3) uint8 arrays."""
        def run(rows: np.ndarray) -> list[PairScore]:
            sift = self._sift()
            return [_score(sift, self._cached(current[i]), self._cached(real_next[i]),
                           sift.features(generated_next[i]), self.cfg) for i in rows]

        return map_in_threads(run, len(current), self.workers)


def summarise(scores: list[PairScore], cfg: HomographyConfig = HomographyConfig()) -> dict:
    """Mean and standard deviation of E over scorable pairs, with every pair accounted for."""
    errors = np.array([s.error for s in scores if s.error is not None], float)
    counts = {status: sum(s.status == status for s in scores)
              for status in ("scored", "generated_failed", "real_unscorable")}
    return {
        "pairs": len(scores), **counts,
        "error_mean": float(errors.mean()) if len(errors) else None,
        "error_std": float(errors.std()) if len(errors) else None,
        "similarity_mean": float(1 - errors.mean()) if len(errors) else None,
        "inliers_real_median": float(np.median([s.inliers_real for s in scores])) if scores else None,
        "config": asdict(cfg),
    }
