"""Paper-scale checks (``python -m pytest -m slow``): the 10K-sample dataset and its 2K/5K/8K subsets."""

from __future__ import annotations

from pathlib import Path

import pytest

from dataset_tools.info import info
from dataset_tools.subsample import subsample
from dataset_tools.validate import validate
from mghdata.lerobot_bridge import mcap_to_lerobot
from mghdata.pilots import ExpertPilot
from mghdata.recorder import RecordBudget, record
from mghdata.vehicles.sim import SimConfig, SimQuad


@pytest.mark.slow
def test_paper_scale_dataset_and_subsets(tmp_path: Path) -> None:
    log = tmp_path / "room.mcap"
    summary = record(SimQuad(SimConfig(camera_fps=5.0)), ExpertPilot(), log, RecordBudget(samples=10_000),
                     seed=1, progress=False)
    assert summary.samples >= 10_000
    assert 0.6 <= summary.success_rate < 1.0  # like the paper's human pilot: mostly good, not perfect
    assert validate(log) == []
    mcap_to_lerobot(log, tmp_path / "room", image_size=64, progress=False)
    assert info(tmp_path / "room")["samples"] == summary.samples
    for n in (2000, 5000, 8000):
        out = tmp_path / f"room-{n // 1000}k"
        result = subsample(tmp_path / "room", out, samples=n, seed=0)
        assert n - 150 <= result["samples"] <= n  # whole episodes of at most 100 samples
        assert validate(out) == []
