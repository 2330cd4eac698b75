"""Paper-scale checks (``python -m pytest -m slow``): the 10K-sample dataset and its 2K/5K/8K subsets."""

from __future__ import annotations

from pathlib import Path

import pytest

from dataset_tools.info import info
from dataset_tools.subsample import subsample
from dataset_tools.validate import validate
from mghdata.lerobot.bridge import mcap_to_lerobot
from mghdata.quadroom.pilots import ExpertPilot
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


@pytest.mark.slow
def test_mgh_learns_the_flight_task_from_expert_data(tmp_path: Path) -> None:
    """MGH on 6K expert samples and a 2-epoch world model: after 3K real samples its kept policy (the best
    evaluation) flies unseen test seeds to the target far more often than the untrained policy (5 min on
    2 cores)."""
    from mghdata.quadroom.evaluation import fly_policy
    from train.gan import GanConfig
    from train.gan import train as train_gan
    from train.goal_policy import GoalPolicy
    from train.mgh import MghConfig
    from train.mgh import train as train_mgh

    log = tmp_path / "room.mcap"
    record(SimQuad(SimConfig(camera_fps=5.0)), ExpertPilot(), log, RecordBudget(samples=6000), seed=1,
           progress=False)
    mcap_to_lerobot(log, tmp_path / "room", image_size=64, progress=False)
    gan = train_gan(GanConfig(dataset=str(tmp_path / "room"), output=str(tmp_path / "gan"), epochs=2),
                    progress=False)
    run = train_mgh(MghConfig(dataset=str(tmp_path / "room"), output=str(tmp_path / "mgh"), world_model=str(gan),
                              real_samples=3000, eval_every=1000), progress=False)
    untrained = GoalPolicy.load(run / "checkpoints" / "policy-000000.safetensors")
    untrained.actor.apply(lambda m: m.reset_parameters() if hasattr(m, "reset_parameters") else None)
    before = fly_policy(untrained, 20)["success_rate"]
    after = fly_policy(GoalPolicy.load(run), 20)["success_rate"]
    assert after >= before + 0.3, (before, after)


@pytest.mark.slow
def test_ppo_from_bc_beats_bc_and_ppo_from_scratch_on_air_to_ground(cgf_dataset: Path, tmp_path: Path) -> None:
    """BC on 40 rule-based engagements, then 60K agent-steps of four-worker PPO from it, beats the BC
    policy and PPO from scratch on 100 held-out a2g-3v2 engagements (3 min 20 s on 2 cores)."""
    from eval.tactical import fly
    from mghdata.tactical.vec_env import TacticalVecEnv
    from train.bc import BCConfig
    from train.bc import train as train_bc
    from train.ppo import PPOConfig
    from train.ppo import train as train_ppo
    from train.tactical_policy import TacticalPolicyPilot

    bc = train_bc(BCConfig(dataset=str(cgf_dataset), output=str(tmp_path / "bc"), batch_size=128), progress=False)
    runs = {"bc+rl": train_ppo(PPOConfig(output=str(tmp_path / "bc-rl"), scenario="a2g-3v2", algo="four-worker",
                                         init=str(bc), steps=60_000), progress=False),
            "rl": train_ppo(PPOConfig(output=str(tmp_path / "rl"), scenario="a2g-3v2", algo="four-worker",
                                      steps=60_000), progress=False), "bc": bc}
    layout = TacticalVecEnv("a2g-3v2", 1, layout="groups").layout
    hit = {k: fly("a2g-3v2", TacticalPolicyPilot.load(run, layout), 100)["enemy_hit"] for k, run in runs.items()}
    assert hit["bc+rl"] > hit["bc"] + 30, hit
    assert hit["bc+rl"] > hit["rl"] + 150, hit
