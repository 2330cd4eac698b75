"""The coverage study (dissertation ch. 6, issue 27): every learner setting x seeds, trained as Ray tasks.

``python bench/bench_coverage.py --part study`` runs it and evaluates the runs with :mod:`eval.coverage`.
A run is a plain ``train a2c|a3c|adqn`` run folder, so the study is resumable: finished runs are kept,
a stopped run goes on from its last checkpoint (``--resume``), one never started starts afresh.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import torch

from mghdata.parallel import start_ray
from train.discrete import RLConfig
from train.run import run_started

SETTINGS: dict[str, dict] = {
    "a2c": {"algo": "a2c"},
    "a3c": {"algo": "a3c"},
    "adqn": {"algo": "adqn"},
    "a2c-groups": {"algo": "a2c", "encoder": "groups"},
    "a2c-groups-ue2": {"algo": "a2c", "encoder": "groups", "update_every": 2, "lr": 1e-3, "entropy_coef": 0.003},
    "a3c-groups": {"algo": "a3c", "encoder": "groups"},
    "adqn-groups": {"algo": "adqn", "encoder": "groups"},
    "adqn-groups-nstep": {"algo": "adqn", "encoder": "groups", "q_target": "n-step"},
}
"""The study's learner settings: the three with Table 5.1 exactly, each with ``--encoder groups`` instead of Table
5.1's MLPs (every other setting Table 5.1's), and A2C with groups and 25 times the updates (Table 5.1's 250 Adam
steps of lr 1e-4 move no weight more than ~0.025; an update every 2 steps at lr 1e-3 gives 6,250 of ten times the
size, with a smaller entropy bonus so the policy can commit), and ADQN with groups and n-step targets (Mnih et al.
2016's asynchronous n-step Q-learning: a 50-step rollout's rewards reach every one of its Q values at once)."""


def train_one(run: str, settings: dict, seed: int, episodes: int) -> str:
    """Train one study run, or finish it: a finished run is kept, a stopped one resumed from its last checkpoint."""
    torch.set_num_threads(1)
    if not (Path(run) / "summary.json").exists():
        resume = run_started(Path(run))
        cfg = RLConfig(output=run, episodes=episodes, seed=seed, **settings)
        importlib.import_module(f"train.{cfg.algo}").train(cfg, overwrite=not resume, resume=resume, progress=False)
    return run


def train_all(settings: dict[str, dict], seeds: int, episodes: int, out: Path, ray_address: str | None = None,
              parallel: int = 2) -> list[Path]:
    """Every (setting, seed) run, ``out/NAME-seedK``, as a Ray task: local processes (``parallel`` at once) or a
    cluster's cores (then ``out`` must be storage every node sees). Returns the run folders."""
    import ray
    from tqdm import tqdm

    out = out.resolve()
    plan = [(out / f"{name}-seed{seed}", name, seed) for name in settings for seed in range(seeds)]
    todo = [(run, name, seed) for run, name, seed in plan if not (run / "summary.json").exists()]
    if todo:
        owns_ray = start_ray(ray_address, parallel)
        try:
            task = ray.remote(num_cpus=1)(train_one)
            pending = [task.remote(str(run), settings[name], seed, episodes) for run, name, seed in todo]
            with tqdm(total=len(plan), initial=len(plan) - len(todo), desc="coverage study runs") as bar:
                while pending:
                    done, pending = ray.wait(pending, num_returns=1)
                    ray.get(done[0])
                    bar.update()
        finally:
            if owns_ray:
                ray.shutdown()
    return [run for run, _, _ in plan]
