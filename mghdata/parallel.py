"""Work on a few threads at once, for OpenCV calls that release the GIL (SIFT, optical flow, JPEG decoding)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np


def map_in_threads(run: Callable[[np.ndarray], list], n: int, workers: int) -> list:
    """``run`` on ``workers`` contiguous chunks of ``range(n)`` at once, results in order."""
    chunks = [c for c in np.array_split(np.arange(n), workers) if len(c)]
    with ThreadPoolExecutor(workers) as pool:
        return [item for part in pool.map(run, chunks) for item in part]
