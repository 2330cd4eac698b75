"""``mghdata eval policy``: a trained goal policy flown on the test seeds of the QuadRoom protocol
(:mod:`mghdata.quadroom.evaluation`)."""

from __future__ import annotations

import json
from pathlib import Path

from mghdata.quadroom.evaluation import TEST_SEED, fly_policy
from train.goal_policy import GoalPolicy


def eval_policy(run: str | Path, episodes: int = 50, out: str | Path | None = None, seed: int = TEST_SEED,
                max_steps: int = 100) -> dict:
    """``mghdata eval policy``: load a run's (or a file's) policy, fly it, optionally write metrics.json."""
    policy = GoalPolicy.load(run)
    result = fly_policy(policy, episodes, seed, max_steps, policy.encoder.image_size)
    result["policy"] = str(run)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result
