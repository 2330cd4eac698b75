"""Reading learning curves: when a run reached its threshold, when it converged, which evaluation was best."""

from __future__ import annotations

import numpy as np


def convergence(real_samples: list[int], success: list[float], threshold: float = 0.9,
                tolerance: float = 0.1) -> dict:
    """When a learning curve reached ``threshold``, and when it converged.

    Converged: the first evaluation at or above ``threshold`` after which no
    evaluation falls below ``threshold - tolerance`` (a 20-episode estimate of
    90 % success has a standard error of about 7 points). None when never.
    """
    reached = next((n for n, s in zip(real_samples, success) if s >= threshold), None)
    converged = None
    for k, (n, s) in enumerate(zip(real_samples, success)):
        if s >= threshold and all(later >= threshold - tolerance for later in success[k:]):
            converged = n
            break
    return {"threshold": threshold, "tolerance": tolerance, "samples_to_threshold": reached,
            "samples_to_convergence": converged}


def best_evaluation(success: list[float]) -> int:
    """Index of the best evaluation of a learning curve, the latest of equals (more training, same score)."""
    return len(success) - 1 - int(np.argmax(success[::-1]))
