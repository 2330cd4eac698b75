"""The coverage study's fan-out: runs as Ray tasks in local processes, resumable (finished runs kept, stopped ones
continued from their last checkpoint)."""

from __future__ import annotations

import json

from eval.coverage_study import SETTINGS, train_all, train_one
from train.discrete import RLConfig

TINY = {"algo": "a2c", "encoder": "groups", "workers": 2, "update_every": 5, "checkpoints": 2,
        "env_options": {"grid_size": 16, "users_per_group": 2, "episode_steps": 10}}


def rows(run) -> list[str]:
    return (run / "metrics.jsonl").read_text().splitlines()


def test_study_runs_fan_out_as_ray_tasks(tmp_path):
    runs = train_all({"tiny": TINY}, seeds=2, episodes=4, out=tmp_path)
    assert [r.name for r in runs] == ["tiny-seed0", "tiny-seed1"]
    for run in runs:
        assert json.loads((run / "summary.json").read_text())["episodes"] == 4
        assert [json.loads(r)["episode"] for r in rows(run)] == [1, 2, 3, 4]


def test_a_study_run_is_kept_when_finished_and_resumed_when_stopped(tmp_path):
    run = tmp_path / "tiny-seed0"
    train_one(str(run), TINY, seed=0, episodes=2)
    finished = (run / "summary.json").stat().st_mtime_ns
    train_one(str(run), TINY, seed=0, episodes=2)
    assert (run / "summary.json").stat().st_mtime_ns == finished  # not trained again
    # a run stopped at its checkpoint of episode 2, on its way to 4: no summary yet
    (run / "summary.json").unlink()
    before = rows(run)
    train_one(str(run), TINY, seed=0, episodes=4)
    after = rows(run)
    assert after[:2] == before and [json.loads(r)["episode"] for r in after] == [1, 2, 3, 4]  # went on, not redone
    assert json.loads((run / "summary.json").read_text())["episodes"] == 4


def test_study_settings_are_valid_configs():
    for name, settings in SETTINGS.items():
        cfg = RLConfig(output=f"runs/{name}", **settings)
        assert cfg.env == "coverage" and cfg.preset == "li2019"
