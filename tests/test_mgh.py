"""The MGH loop (train ddpg): variants switch the right parts, real samples are counted exactly, policies
round-trip, fly as pilots and evaluate from the CLI. Tiny settings on the session's 32x32 QuadRoom dataset."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from mghdata.errors import BadArgumentError, BadInputError
from train.curves import best_evaluation, convergence
from train.ddpg import EpisodeBuffer
from train.goal_policy import GoalPolicy
from train.mgh import VARIANTS, MghConfig, train

TINY = {"real_samples": 60, "pretrain_updates": 10, "updates_per_episode": 5, "encoder_epochs": 1,
        "model_rollouts": 4, "horizon": 2, "gan_batch": 8, "eval_every": 30, "eval_episodes": 2, "max_steps": 30,
        "batch_size": 32, "hidden": (32, 32), "threads": 1}


def tiny(dataset: Path, out: Path, variant: str, world_model: Path | None = None, **kw) -> MghConfig:
    return MghConfig(dataset=str(dataset), output=str(out), variant=variant,
                     world_model=str(world_model) if world_model else None, **{**TINY, **kw})


@pytest.fixture(scope="module")
def runs(quad_dataset: Path, gan_run: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("mgh")
    return {v: train(tiny(quad_dataset, root / v, v, gan_run if VARIANTS[v][1] else None), progress=False)
            for v in VARIANTS}


def summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def test_variants_switch_her_and_world_model_transitions_and_nothing_else(runs: dict[str, Path]) -> None:
    for variant, (her, model) in VARIANTS.items():
        s = summary(runs[variant])
        assert (s["her_relabelled"] > 0) == her, variant
        assert (s["generated_transitions"] > 0) == model, variant
        assert (s["gan_updates"] > 0) == model, variant
        # Everything else is the same loop: same budget, same number of gradient updates per episode.
        assert s["real_samples"] == TINY["real_samples"]
        assert s["gradient_updates"] == TINY["pretrain_updates"] + s["episodes"] * TINY["updates_per_episode"]


def test_real_sample_counter_is_exact(runs: dict[str, Path]) -> None:
    for run in runs.values():
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        assert sum(r["steps"] for r in rows) == rows[-1]["real_samples"] == TINY["real_samples"]
        assert all(r["steps"] <= TINY["max_steps"] for r in rows)
        evals = [json.loads(line) for line in (run / "evals.jsonl").read_text().splitlines()]
        assert evals[0]["real_samples"] == 0 and evals[-1]["real_samples"] == TINY["real_samples"]
        assert [e["real_samples"] for e in evals] == sorted(e["real_samples"] for e in evals)


def test_run_folder_has_config_checkpoints_and_summary(runs: dict[str, Path]) -> None:
    run = runs["mgh"]
    config = (run / "config.yaml").read_text()
    assert "variant: mgh" in config and "dataset_hash" in config and "world_model_fidelity" in config
    assert (run / "checkpoints" / "policy.safetensors").exists()
    assert len(list((run / "checkpoints").glob("policy-*.safetensors"))) == len(
        (run / "evals.jsonl").read_text().splitlines())
    assert any((run / "tensorboard").iterdir())
    assert summary(run)["convergence"]["threshold"] == 0.9


def test_the_run_keeps_its_best_evaluation_or_with_keep_best_off_its_last(
        runs: dict[str, Path], quad_dataset: Path, tmp_path: Path) -> None:
    assert best_evaluation([0.0, 0.9, 0.4, 0.9, 0.5]) == 3 and best_evaluation([0.2]) == 0
    last = train(tiny(quad_dataset, tmp_path / "last", "ddpg", keep_best=False), progress=False)
    for run, keep_best in ((runs["ddpg"], True), (runs["mgh"], True), (last, False)):
        evals = [json.loads(line) for line in (run / "evals.jsonl").read_text().splitlines()]
        chosen = evals[best_evaluation([e["success_rate"] for e in evals]) if keep_best else -1]["real_samples"]
        kept = (run / "checkpoints" / "policy.safetensors").read_bytes()
        assert kept == (run / "checkpoints" / f"policy-{chosen:06d}.safetensors").read_bytes()
        assert summary(run)["kept_policy"] == chosen


def test_policy_checkpoint_round_trip_and_damage(runs: dict[str, Path], tmp_path: Path) -> None:
    policy = GoalPolicy.load(runs["mgh"])
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (5, 32, 32, 3), dtype=np.uint8)
    states = rng.normal(size=(5, 6)).astype(np.float32)
    goals = np.tile([1.0, 0.5, 0.5, 0.9], (5, 1)).astype(np.float32)
    actions = policy(images, states, goals)
    assert actions.shape == (5, 3) and np.all(np.abs(actions) <= 1)
    policy.save(tmp_path / "p.safetensors")
    np.testing.assert_array_equal(GoalPolicy.load(tmp_path / "p.safetensors")(images, states, goals), actions)
    (tmp_path / "p.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(BadInputError, match="cannot load policy weights"):
        GoalPolicy.load(tmp_path / "p.safetensors")
    with pytest.raises(BadInputError, match="no policy checkpoint"):
        GoalPolicy.load(tmp_path / "missing")


def test_offline_flies_nothing(quad_dataset: Path, tmp_path: Path) -> None:
    run = train(tiny(quad_dataset, tmp_path / "off", "ddpg-her", offline=True, offline_rounds=3, eval_every=3),
                progress=False)
    s = summary(run)
    assert s["real_samples"] == 0 and s["episodes"] == 3
    assert s["gradient_updates"] == TINY["pretrain_updates"] + 3 * TINY["updates_per_episode"]


def test_bad_settings_and_inputs_are_clear_errors(quad_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(BadArgumentError, match="give --world-model"):
        tiny(quad_dataset, tmp_path / "x", "mgh")
    with pytest.raises(BadArgumentError, match="--variant"):
        tiny(quad_dataset, tmp_path / "x", "ppo")
    with pytest.raises(BadInputError):
        train(tiny(tmp_path / "no-such-dataset", tmp_path / "x", "ddpg"), progress=False)
    with pytest.raises(BadInputError, match="world-model checkpoint"):
        train(tiny(quad_dataset, tmp_path / "x", "mgh", tmp_path / "no-model"), progress=False)


def test_success_ends_episode_and_collisions_are_terminal() -> None:
    buffer = EpisodeBuffer(success_ends_episode=True)
    desired = np.array([1, 0.5, 0.5, 0.9], np.float32)
    reached = np.array([[0, 0, 0, 0], [1, 0.5, 0.5, 0.5], [1, 0.5, 0.5, 0.9]], np.float32)
    buffer.add_episode(np.array([[0.0], [1.0], [2.0]]), reached, desired, np.zeros((2, 3)))
    buffer.add_episode(np.array([[10.0], [11.0], [12.0]]), np.zeros((3, 4)), desired, np.zeros((2, 3)),
                       terminal=np.array([0, 1]))
    batch = buffer.sample(200, np.random.default_rng(0), None,
                          lambda a, d, i: (np.abs(a[:, 3] - d[:, 3]) < 0.1).astype(np.float32))
    expected = {0.0: 0.0, 1.0: 1.0, 10.0: 0.0, 11.0: 1.0}  # 1: reaches the goal; 11: the collision
    assert set(batch["obs"][:, 0]) == set(expected)
    for obs, done in zip(batch["obs"][:, 0], batch["done"]):
        assert done == expected[obs], obs


def test_convergence_needs_to_reach_and_hold_the_threshold() -> None:
    samples = [0, 1000, 2000, 3000, 4000]
    assert convergence(samples, [0.0, 0.95, 0.5, 0.9, 0.85]) == {
        "threshold": 0.9, "tolerance": 0.1, "samples_to_threshold": 1000, "samples_to_convergence": 3000}
    assert convergence(samples, [0.0, 0.2, 0.5, 0.6, 0.7])["samples_to_convergence"] is None


def test_cli_trains_evaluates_and_flies_the_policy(capsys: pytest.CaptureFixture, runs: dict[str, Path],
                                                  quad_dataset: Path, tmp_path: Path) -> None:
    from test_cli import run

    code, out, err = run(capsys, "eval", "policy", str(runs["ddpg"]), "--episodes", "3", "-o", str(tmp_path / "ev"))
    assert code == 0, err
    assert "success" in out and json.loads((tmp_path / "ev" / "metrics.json").read_text())["episodes"] == 3
    code, out, err = run(capsys, "record", "--source", "sim", "--pilot", f"policy:{runs['mgh']}", "--episodes", "2",
                         "--max-steps", "10", "-o", str(tmp_path / "fly.mcap"))
    assert code == 0, err
    assert "2 episodes" in out
    code, _, err = run(capsys, "eval", "policy", str(tmp_path / "nothing"))
    assert code == 1 and "no policy checkpoint" in err and "Traceback" not in err
    config = tmp_path / "cfg.yaml"
    config.write_text(yaml.safe_dump({**TINY, "hidden": list(TINY["hidden"])}))
    code, out, err = run(capsys, "train", "ddpg", "--dataset", str(quad_dataset), "--variant", "ddpg",
                         "--real-samples", "20", "--config", str(config), "-o", str(tmp_path / "cli-run"))
    assert code == 0, err
    assert "20 real samples" in out


def test_ctrl_c_keeps_the_policy_and_the_summary(quad_dataset: Path, tmp_path: Path) -> None:
    import os
    import signal
    import threading
    import time

    out = tmp_path / "stopped"

    def interrupt_once_flying() -> None:
        while not (out / "metrics.jsonl").exists() or not (out / "metrics.jsonl").read_text():
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_once_flying, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        train(tiny(quad_dataset, out, "ddpg-her", real_samples=100_000, eval_every=100_000), progress=False)
    s = summary(out)
    assert s["interrupted"] and 0 < s["real_samples"] < 100_000
    GoalPolicy.load(out)  # the kept policy is there and loads


def _rows(run: Path, stream: str) -> list[dict]:
    return [{k: v for k, v in json.loads(line).items() if k != "time_s"}
            for line in (run / f"{stream}.jsonl").read_text().splitlines()]


def test_a_stopped_run_resumes_to_the_figures_of_a_straight_run(runs: dict[str, Path], quad_dataset: Path,
                                                              gan_run: Path, tmp_path: Path) -> None:
    cfg = tiny(quad_dataset, tmp_path / "resumed", "mgh", gan_run)
    stopped = train(replace(cfg, real_samples=30), progress=False)
    assert summary(stopped)["real_samples"] == 30
    with (stopped / "metrics.jsonl").open("a") as f:  # as if it had flown on past its checkpoint, then crashed
        f.write(json.dumps({"episode": 9, "real_samples": 99}) + '\n{"episode": 1')
    run = train(cfg, resume=True, progress=False)
    straight = runs["mgh"]
    assert _rows(run, "evals") == _rows(straight, "evals") and len(_rows(run, "evals")) == 3
    assert _rows(run, "metrics") == _rows(straight, "metrics")
    ignore = ("wall_time_s", "updates_per_s")
    assert ({k: v for k, v in summary(run).items() if k not in ignore}
            == {k: v for k, v in summary(straight).items() if k not in ignore})
    kept = run / "checkpoints" / "policy.safetensors"
    assert kept.read_bytes() == (straight / "checkpoints" / "policy.safetensors").read_bytes()
    GoalPolicy.load(run)
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["real_samples"] == 60 and "dataset_hash" in config["provenance"]
    with pytest.raises(BadInputError, match=r"other settings \(horizon\)"):
        train(replace(cfg, horizon=1), resume=True, progress=False)
    with pytest.raises(BadInputError, match="no checkpoint to resume from"):
        train(tiny(quad_dataset, tmp_path / "never-run", "ddpg"), resume=True, progress=False)


def test_the_networks_run_on_the_cpu(quad_dataset: Path, tmp_path: Path) -> None:
    assert tiny(quad_dataset, tmp_path / "x", "ddpg").device == "cpu"
    with pytest.raises(BadArgumentError, match="--device cuda"):
        tiny(quad_dataset, tmp_path / "x", "ddpg", device="cuda")


def test_study_runs_every_variant_reports_figures_and_resumes(quad_dataset: Path, gan_run: Path,
                                                              tmp_path: Path) -> None:
    from eval.studies.mgh import study

    work = tmp_path / "work"
    work.mkdir()
    (work / "data-100").symlink_to(quad_dataset)
    (work / "gan-100").symlink_to(gan_run)
    overrides = {k: v for k, v in TINY.items() if k != "real_samples"}
    kw = {"rq1": False, "rq2": True, "seeds": 2, "sizes": (100,), "work": work, "real_samples": 30, "jobs": 1,
          "overrides": overrides, "test_episodes": 3}
    metrics = study(quad_dataset, tmp_path / "study", **kw)
    assert [g["label"] for g in metrics["rq2"]] == ["ddpg", "ddpg-her", "ddpg-gan", "mgh"]
    for g in metrics["rq2"]:
        assert g["seeds"] == 2 and g["real_samples"][0] == 0 and g["real_samples"][-1] == 30
        assert 0 <= g["kept_policy_test_success"] <= 1 and len(g["mean"]) == len(g["real_samples"])
    tests = sorted((tmp_path / "study" / "runs").glob("*/test/metrics.json"))
    assert len(tests) == 8 and all(json.loads(t.read_text())["episodes"] == 3 for t in tests)
    page = (tmp_path / "study" / "report.html").read_text()
    assert "RQ2 (Figure 4)" in page and page.count('data-toggle="chart1-') == 5  # four variants, the threshold
    stamps = [t.stat().st_mtime_ns for t in tests]
    assert study(quad_dataset, tmp_path / "study", **kw) == metrics  # finished runs are reused, not redone
    assert [t.stat().st_mtime_ns for t in tests] == stamps
    # Runs finished elsewhere (their JSON files copied in) need neither subsets nor world models.
    assert study(quad_dataset, tmp_path / "study", **{**kw, "work": tmp_path / "no-work"}) == metrics
    assert not (tmp_path / "no-work").exists()



def test_study_resumes_a_world_model_it_was_interrupted_training(quad_dataset: Path, tmp_path: Path) -> None:
    """A GAN folder without fidelity.json is unfinished: the study resumes it, keeping the epochs it has."""
    from eval.studies.mgh import _prepare

    work = tmp_path / "work"
    work.mkdir()
    (work / "data-100").symlink_to(quad_dataset)
    _prepare(quad_dataset, work, {100}, gan_epochs=1, seed=0)
    gan = work / "gan-100"
    first = (gan / "metrics.jsonl").read_text()
    (gan / "fidelity.json").unlink()  # as if stopped after its last epoch
    _prepare(quad_dataset, work, {100}, gan_epochs=2, seed=0)
    resumed = (gan / "metrics.jsonl").read_text()
    assert resumed.startswith(first) and [json.loads(line)["epoch"] for line in resumed.splitlines()] == [1, 2]
    assert (gan / "fidelity.json").exists()
