"""Pilots by name for every domain, ``policy:RUN`` included: the one place a trained run becomes a pilot.

Capture code (``mghdata``) knows the scripted and random pilots only; a ``policy:RUN``
needs the networks of ``train``, so the commands resolve pilot names here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mghdata.coverage.log import BASELINE_PILOTS, CoveragePilot, baseline_pilot
from mghdata.errors import BadArgumentError
from mghdata.quadroom.pilots import Pilot, make_pilot
from mghdata.tactical.log import TACTICAL_PILOTS, TacticalPilot, rules_or_random_pilot
from mghdata.tactical.vec_env import TacticalVecEnv

POLICY = "policy:"


def _run(name: str) -> Path:
    return Path(name.removeprefix(POLICY))


def quad_pilot(name: str) -> Pilot:
    """QuadRoom: ``expert``, ``random``, ``keyboard`` or ``policy:RUN`` (a ``train ddpg`` run)."""
    if name.startswith(POLICY):
        from train.goal_policy import GoalPolicy, PolicyPilot

        return PolicyPilot(GoalPolicy.load(_run(name)))
    return make_pilot(name)


def coverage_pilot(name: str, seed: int | None = None, deterministic: bool = False) -> tuple[CoveragePilot, dict]:
    """Coverage: a baseline or ``policy:RUN`` (a ``train a2c|a3c|adqn`` run; ``deterministic``: argmax, as the
    test protocol acts); also the env settings it needs."""
    if name.startswith(POLICY):
        from train.discrete import DiscretePolicy, coverage_settings

        policy = DiscretePolicy.load(_run(name), deterministic=deterministic, seed=seed or 0)
        if policy.meta.get("env") != "coverage":
            raise BadArgumentError(f"{name}: trained on {policy.meta.get('env')}, not the coverage env")
        settings = coverage_settings(policy.meta)
        settings.pop("reward", None)
        return (lambda obs, env: policy(obs)), settings
    if name in BASELINE_PILOTS:
        return baseline_pilot(name, seed), {}
    raise BadArgumentError(f"--pilot {name!r}: coverage pilots are policy:RUN, {', '.join(BASELINE_PILOTS)}")


def tactical_pilot(name: str, seed: int | None = None) -> TacticalPilot:
    """Tactical: ``rules`` (alias ``expert``), ``random`` or ``policy:RUN`` (a ``train bc`` / ``train ppo`` run,
    sampling its actions as in training); a bad run fails before anything is flown."""
    if not name.startswith(POLICY):
        return rules_or_random_pilot(name, seed)
    from train.tactical_policy import TacticalPolicyPilot, load_policy

    model, _ = load_policy(_run(name))
    flyers: list[TacticalPolicyPilot] = []  # built on the first call, when the env's layout is known

    def fly(obs: np.ndarray, mask: np.ndarray, env: TacticalVecEnv) -> tuple[np.ndarray, np.ndarray]:
        if not flyers:
            flyers.append(TacticalPolicyPilot(model, env.layout, seed=seed or 0))
        return flyers[0](obs, mask)

    return fly


__all__ = ["POLICY", "TACTICAL_PILOTS", "coverage_pilot", "quad_pilot", "tactical_pilot"]
