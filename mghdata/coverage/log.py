"""Record coverage-env episodes to an MCAP log, like any flight: ``record --source coverage``.

Per step: ``/coverage/state`` (``mghdata.CoverageState``: UAV and user cells,
every user's SINR, outages, reward), ``/pilot/action`` (the joint action and
each UAV's move), ``/coverage/image`` (a top-down render, so Foxglove shows
the arena) and ``/scene`` (``foxglove.SceneUpdate``: UAVs and users for the 3D
panel, see :mod:`.scene`); ``/episode`` marks starts and ends. Ctrl-C stops after the step in
progress and leaves a finished, readable file.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mghdata import __version__
from mghdata.coverage.env import CoverageEnv
from mghdata.coverage.protocol import CoveragePilot
from mghdata.coverage.scene import scene_message
from mghdata.coverage.sim import decode_joint_action
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_COVERAGE, TOPIC_COVERAGE_IMAGE, TOPIC_EPISODE, TOPIC_SCENE
from mghdata.log.writer import FlightLogWriter
from mghdata.recorder import StopRequest

STEP_NS = 1_000_000_000
"""Log time advances one second per env step (the env has no physical clock)."""

BASELINE_PILOTS = ("gradient", "oracle", "static", "random")


def baseline_pilot(name: str, seed: int | None = None) -> CoveragePilot:
    """The coverage baselines as pilots: ``gradient`` (the original's heuristic: the paper's greedy), ``oracle``
    (the best joint move at the users' true next positions: an upper reference), ``static`` (stay), ``random``."""
    rng = np.random.default_rng(seed)
    pilots: dict[str, CoveragePilot] = {
        "gradient": lambda obs, env: env.gradient_action(),
        "oracle": lambda obs, env: env.oracle_action(),
        "static": lambda obs, env: 0,
        "random": lambda obs, env: int(rng.integers(env.action_space.n)),
    }
    return pilots[name]


@dataclass
class CoverageRecording:
    path: Path
    episodes: int
    steps: int
    mean_sinr_db: float
    interrupted: bool


def record_coverage(env: CoverageEnv, pilot: CoveragePilot, output: str | Path, episodes: int,
                    seed: int | None = None, pilot_name: str = "", warmup: int = 0) -> CoverageRecording:
    """Fly ``episodes`` episodes with ``pilot`` and log every step after the first ``warmup`` of each (the test
    protocol's unscored steps: :mod:`mghdata.coverage.protocol`)."""
    meta = {"source": "coverage", "vehicle": "coverage-env", "software": f"mghdata {__version__}",
            "seed": seed, "pilot": pilot_name, "environment": asdict(env.cfg),
            "control_rate_hz": STEP_NS / 1e9}
    names = ["joint"] + [f"uav{i}" for i in range(env.cfg.n_uavs)]
    t = steps = 0
    sinr_sum = 0.0
    finished = 0
    with FlightLogWriter(output, meta) as log, StopRequest() as stop:
        for episode in range(episodes):
            if stop.requested:
                break
            obs, info = env.reset(seed=None if seed is None else seed * 1_000_003 + episode)
            log.write_json(TOPIC_EPISODE, t, {"episode": episode, "event": "start", "seed": seed})
            truncated, step = False, 0
            while not truncated and not stop.requested:
                action = int(pilot(obs, env))
                obs, reward, _, truncated, info = env.step(action)
                step += 1
                if step <= warmup:
                    continue
                t += STEP_NS
                log.write_json(TOPIC_ACTION, t, {"episode": episode, "step": step, "names": names,
                                                 "values": [action, *decode_joint_action(action, env.cfg.n_uavs)
                                                            .tolist()]})
                log.write_json(TOPIC_COVERAGE, t, {
                    "episode": episode, "step": step, "uav_cells": info["uavs"].tolist(),
                    "user_cells": np.round(info["users"], 3).tolist(), "cell_size_m": env.cfg.cell_size_m,
                    "sinr_db": np.round(info["sinr_db"], 3).tolist(), "mean_sinr_db": info["mean_sinr_db"],
                    "outages": info["outages"], "new_outages": info["new_outages"], "reward": reward})
                log.write_image(t, _render(env), topic=TOPIC_COVERAGE_IMAGE, frame_id="arena", fmt="png")
                log.write_json(TOPIC_SCENE, t, scene_message(env.cfg, info["uavs"].tolist(), info["users"].tolist(),
                                                             info["sinr_db"].tolist(), t))
                sinr_sum += info["mean_sinr_db"]
                steps += 1
            outcome = "timeout" if truncated else "interrupted"
            log.write_json(TOPIC_EPISODE, t, {"episode": episode, "event": "end", "outcome": outcome, "steps": step})
            finished += 1
    return CoverageRecording(Path(output), finished, steps, sinr_sum / max(steps, 1), stop.requested)


def _render(env: CoverageEnv) -> np.ndarray:
    previous, env.render_mode = env.render_mode, "rgb_array"
    try:
        return env.render()
    finally:
        env.render_mode = previous
