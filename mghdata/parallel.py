"""Parallel work: a few threads for OpenCV calls that release the GIL (SIFT, optical flow, JPEG decoding), and
Ray for the training stages' workers and the studies' runs."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from mghdata.errors import MghdataError


def map_in_threads(run: Callable[[np.ndarray], list], n: int, workers: int) -> list:
    """``run`` on ``workers`` contiguous chunks of ``range(n)`` at once, results in order."""
    chunks = [c for c in np.array_split(np.arange(n), workers) if len(c)]
    with ThreadPoolExecutor(workers) as pool:
        return [item for part in pool.map(run, chunks) for item in part]


def start_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Join the Ray cluster at ``address`` (or start a local Ray of ``num_cpus`` cores) unless this process is
    already in one; True when it started or joined here, so the caller shuts it down. A cluster that cannot be
    reached is a one-line error."""
    import ray

    if ray.is_initialized():
        return False
    try:
        ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise MghdataError(f"cannot start or join Ray at {address or 'local'}: {exc}") from None
    return True
