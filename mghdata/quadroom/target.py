"""The flight target: a printable ArUco marker, its detector and the reward rule.

The paper labelled success with a YOLOv8 detector; we use an ArUco marker so the
same detector runs on simulated renders and on real footage with no downloaded
weights. A label is ``(visible, cx, cy, size)`` in normalised image coordinates:
``cx, cy`` the marker centre as fractions of width and height (y down), ``size``
the marker's vertical extent as a fraction of the frame height. Success is the
paper's rule: the target centred in the image and its height matching the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

ARUCO_DICTIONARY = cv2.aruco.DICT_4X4_50
TARGET_MARKER_ID = 0

#: The goal every flight is asked to reach: visible, centred, filling 90 % of the height.
DESIRED_GOAL = np.array([1.0, 0.5, 0.5, 0.9], dtype=np.float32)
#: Success tolerances: centre within 0.1 of the frame, size within 0.1 of the goal.
CENTER_TOLERANCE = 0.1
SIZE_TOLERANCE = 0.1
_DETECTION_WIDTH = 320


@dataclass(frozen=True)
class TargetLabel:
    """What the detector saw in one frame."""

    visible: bool
    cx: float = 0.0
    cy: float = 0.0
    size: float = 0.0

    def as_goal(self) -> np.ndarray:
        """The label as an achieved goal vector ``[visible, cx, cy, size]``."""
        if not self.visible:
            return np.zeros(4, dtype=np.float32)
        return np.array([1.0, self.cx, self.cy, self.size], dtype=np.float32)

    @classmethod
    def from_goal(cls, goal: np.ndarray) -> TargetLabel:
        visible = bool(goal[0] > 0.5)
        return cls(visible, *(float(v) for v in goal[1:4])) if visible else cls(False)


def goal_reached(achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Success test on goal vectors; works on a leading batch axis (HER calls it on arrays)."""
    achieved = np.asarray(achieved, dtype=np.float32)
    desired = np.asarray(desired, dtype=np.float32)
    visible = (achieved[..., 0] > 0.5) & (desired[..., 0] > 0.5)
    centred = np.all(np.abs(achieved[..., 1:3] - desired[..., 1:3]) <= CENTER_TOLERANCE, axis=-1)
    sized = np.abs(achieved[..., 3] - desired[..., 3]) <= SIZE_TOLERANCE
    return visible & centred & sized


def sparse_reward(achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """The paper's sparse reward: 1 on success, 0 otherwise (batched)."""
    return goal_reached(achieved, desired).astype(np.float32)


def marker_image(pixels: int = 600, margin: float = 0.125) -> np.ndarray:
    """The target as an RGB image: the marker with a white quiet zone of ``margin`` per side.

    Print it so the black square is the target height you configure (0.8 m by default).
    """
    inner = int(round(pixels / (1 + 2 * margin)))
    marker = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARY), TARGET_MARKER_ID, inner
    )
    pad = (pixels - inner) // 2
    marker = cv2.copyMakeBorder(marker, pad, pixels - inner - pad, pad, pixels - inner - pad,
                                cv2.BORDER_CONSTANT, value=255)
    return cv2.cvtColor(marker, cv2.COLOR_GRAY2RGB)


class TargetDetector:
    """Finds the target marker in an RGB frame with OpenCV's ArUco detector.

    ``dictionary`` and ``marker_id`` select another printed marker (any OpenCV ArUco dictionary).
    """

    def __init__(self, dictionary: int = ARUCO_DICTIONARY, marker_id: int = TARGET_MARKER_ID) -> None:
        self.marker_id = marker_id
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        # The target is large when it matters (near success it fills the frame); ignoring
        # small candidates keeps detection fast on the busy wall posters.
        params.minMarkerPerimeterRate = 0.1
        # At success the marker fills the frame height, its edges a pixel or two from the border.
        params.minDistanceToBorder = 1
        self._detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)

    def detect(self, rgb: np.ndarray) -> TargetLabel:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if gray.shape[1] > _DETECTION_WIDTH:  # labels are normalised, so detect on a smaller copy
            h = round(gray.shape[0] * _DETECTION_WIDTH / gray.shape[1])
            gray = cv2.resize(gray, (_DETECTION_WIDTH, h), interpolation=cv2.INTER_AREA)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return TargetLabel(False)
        for quad, marker_id in zip(corners, ids.ravel()):
            if marker_id == self.marker_id:
                pts = quad.reshape(4, 2)
                h, w = gray.shape
                centre = pts.mean(axis=0) + 0.5  # OpenCV puts pixel centres on integers
                size = (pts[:, 1].max() - pts[:, 1].min()) / h
                return TargetLabel(True, float(centre[0] / w), float(centre[1] / h), float(size))
        return TargetLabel(False)
