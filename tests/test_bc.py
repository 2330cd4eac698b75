"""Behaviour cloning of the rule-based F-16 and PPO's start from it; the CGF learners' commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mghdata.cli import app
from mghdata.errors import BadInputError
from mghdata.log.reader import FlightLogReader
from train.bc import BCConfig, load_cloning_data, split_engagements, targets, train
from train.ppo import PPOConfig, initial_model, make_batch_env
from train.ppo import train as train_ppo
from train.tactical_policy import as_tensor, load_policy


@pytest.fixture(scope="module")
def bc_run(cgf_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train(BCConfig(dataset=str(cgf_dataset), output=str(tmp_path_factory.mktemp("runs") / "bc"), epochs=12,
                         batch_size=128),
                 progress=False)


def test_bc_imitates_held_out_rule_based_engagements(bc_run: Path, cgf_dataset: Path) -> None:
    rows = [json.loads(x) for x in (bc_run / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["val_loss"] < 0.5 * rows[0]["val_loss"]
    s = json.loads((bc_run / "summary.json").read_text())
    assert s["scenario"] == "a2g-3v2" and s["heads"] == "four-worker"
    assert s["val_head0_accuracy"] > 0.97 and s["val_head1_accuracy"] > 0.97   # self-sensor, fire-sensor
    assert s["val_head1_active_accuracy"] > 0.6                                  # when the rules did fire/designate
    assert s["val_manoeuvre_mse"] < 0.1
    # held-out engagements really were held out: none of them is in the training rows
    data = load_cloning_data(cgf_dataset)
    train_rows, val_rows = split_engagements(data.engagement, 0.1, 0)
    assert not set(data.engagement[train_rows]) & set(data.engagement[val_rows])


def test_bc_beats_chance_where_the_rules_act(bc_run: Path, cgf_dataset: Path) -> None:
    model, _ = load_policy(bc_run)
    data = load_cloning_data(cgf_dataset)
    tactical, mask = targets(data, "four-worker")
    with torch.no_grad():
        heads = model.heads(as_tensor(data.obs)[:, None], torch.as_tensor(mask.astype(np.int8))[:, None])
        _, predicted = heads.mode()
    fired = tactical[:, 1] > 0
    valid_choices = mask[fired][:, 8:8 + 10].sum(1)
    assert (predicted[fired, 1].numpy() == tactical[fired, 1]).mean() > 2 / valid_choices.mean()


def test_ppo_init_starts_from_the_bc_actor_exactly_and_warm_up_leaves_it(bc_run: Path, cgf_dataset: Path,
                                                                           tmp_path: Path) -> None:
    data = load_cloning_data(cgf_dataset)
    obs, mask = as_tensor(data.obs[:500])[:, None], torch.as_tensor(targets(data, "four-worker")[1][:500])[:, None]
    bc, _ = load_policy(bc_run)
    cfg = PPOConfig(output=str(tmp_path / "ppo"), scenario="a2g-3v2", algo="four-worker", init=str(bc_run),
                    steps=1000, num_envs=2, update_every=500, epochs=2, critic_warmup=2)
    model, facts = initial_model(cfg, make_batch_env(cfg, 1))
    assert facts["init_stage"] == "bc" and not facts["init_transfer"]
    with torch.no_grad():
        a, b = bc.heads(obs, mask.to(torch.int8)), model.heads(obs, mask.to(torch.int8))
    assert torch.equal(a.mean, b.mean) and all(torch.equal(x, y) for x, y in zip(a.logits, b.logits))
    run = train_ppo(cfg, progress=False)                       # two updates, both critic warm-up
    after, _ = load_policy(run)
    for k, v in bc.state_dict().items():
        if ".critics." not in f".{k}":
            assert torch.equal(after.state_dict()[k], v), k
    assert any(not torch.equal(after.state_dict()[k], v) for k, v in bc.state_dict().items() if "critics" in k)


def test_bc_resumed_after_two_epochs_ends_as_an_uninterrupted_run(cgf_dataset: Path, tmp_path: Path) -> None:
    import yaml

    from mghdata.errors import BadArgumentError
    from train.run import saved_config

    def cfg(name: str, epochs: int) -> BCConfig:
        return BCConfig(dataset=str(cgf_dataset), output=str(tmp_path / name), epochs=epochs, batch_size=256)

    def rows(run: Path) -> list[dict]:
        return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]

    whole = train(cfg("whole", 3), progress=False)
    part = train(cfg("part", 2), progress=False)
    assert train(saved_config(BCConfig, part, epochs=3), resume=True, progress=False) == part
    assert [r["epoch"] for r in rows(part)] == [r["epoch"] for r in rows(whole)] == [1, 2, 3]
    assert rows(part)[-1] == pytest.approx(rows(whole)[-1])   # model, optimiser and shuffling carried on
    model, meta = load_policy(part)
    assert meta["stage"] == "bc" and model.spec.n_agents >= 1
    summaries = [json.loads((r / "summary.json").read_text()) for r in (part, whole)]
    assert summaries[0]["best_epoch"] == summaries[1]["best_epoch"] and summaries[0]["epochs"] == 3
    provenance = yaml.safe_load((part / "config.yaml").read_text())["provenance"]
    assert provenance["dataset_hash"] and provenance["git_revision"] and provenance["scenario"] == "a2g-3v2"
    with pytest.raises(BadInputError, match="no checkpoint to resume from"):
        train(cfg("never-started", 3), resume=True, progress=False)
    with pytest.raises(BadArgumentError, match="--device"):
        BCConfig(dataset="-", output="-", device="tpu")


def test_bc_refuses_a_dataset_that_is_not_tactical(quad_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="not a tactical dataset"):
        train(BCConfig(dataset=str(quad_dataset), output=str(tmp_path / "bc")), progress=False)


def test_cgf_commands_end_to_end(bc_run: Path, tmp_path: Path, cgf_dataset: Path) -> None:
    runner = CliRunner()
    bc = runner.invoke(app, ["train", "bc", "--dataset", str(cgf_dataset), "--heads", "hybrid", "--epochs", "2",
                             "-o", str(tmp_path / "bc-hybrid")])
    assert bc.exit_code == 0, bc.output
    assert "held-out accuracy tactical" in bc.output
    ppo = runner.invoke(app, ["train", "ppo", "--scenario", "a2g-3v2", "--algo", "hybrid", "--init",
                              str(tmp_path / "bc-hybrid"), "--steps", "4000", "-o", str(tmp_path / "ppo")])
    assert ppo.exit_code == 0, ppo.output
    assert "agent-steps" in ppo.output and "enemy hit" in ppo.output
    report = runner.invoke(app, ["eval", "tactical", str(tmp_path / "ppo"), str(bc_run), "--episodes", "8",
                                 "-o", str(tmp_path / "report")])
    assert report.exit_code == 0, report.output
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert [r["stage"] for r in metrics["runs"]] == ["ppo", "bc"]
    for flown in [*metrics["runs"], metrics["baselines"]["a2g-3v2"]["rules"]]:
        timeouts = round(flown["timeout_rate"] * flown["episodes"])
        alive = flown["alive_at_timeout"]  # a timeout leaves at least one enemy alive, at most every one
        assert sorted(alive) == ["SA-8", "ZSU-23-4_1", "ZSU-23-4_2"]
        assert max(alive.values()) <= timeouts <= sum(alive.values())
    page = (tmp_path / "report" / "report.html").read_text()
    conclusion = page.split('class="conclusion">')[1].split("</p>")[0]
    assert "a2g-3v2: enemy hit per episode" in page and "Timeouts on a2g-3v2" in page
    assert "above the rule-based F-16s" in conclusion or "below the rule-based F-16s" in conclusion
    flight = tmp_path / "ppo.mcap"
    rec = runner.invoke(app, ["record", "--source", "tactical", "--scenario", "a2g-3v2", "--pilot",
                              f"policy:{bc_run}", "--episodes", "2", "--image-every", "0", "-o", str(flight)])
    assert rec.exit_code == 0, rec.output
    assert FlightLogReader(flight).recording()["pilot"] == f"policy:{bc_run}"


@pytest.mark.parametrize("args,message", [
    (["train", "ppo", "--init", "nowhere", "-o", "OUT"], "no such run folder"),
    (["train", "ppo", "--algo", "three-worker", "-o", "OUT"], "--algo: expected one of"),
    (["train", "ppo", "--resume", "-o", "OUT"], "not a run folder"),
    (["eval", "tactical", "nowhere", "-o", "OUT"], "no such run folder"),
    (["record", "--source", "tactical", "--pilot", "policy:nowhere", "--episodes", "1", "-o", "OUT.mcap"],
     "no such run folder"),
])
def test_cgf_commands_fail_in_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    import subprocess
    import sys

    args = [a.replace("OUT", str(tmp_path / "out")) for a in args]
    done = subprocess.run([sys.executable, "-m", "mghdata.cli", *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert message in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_training_curves_are_smoothed_per_update_and_read_at_equal_steps(tmp_path: Path) -> None:
    from eval.tactical import at_steps, training_curve

    rows = [(1000, 0, -500), (1000, 200, 0), (2000, 400, 0)]
    (tmp_path / "metrics.jsonl").write_text("".join(
        json.dumps({"steps": s, "enemy_hit": e, "own_hit": o}) + "\n" for s, e, o in rows))
    curve = training_curve(tmp_path, smoothing=2)
    assert curve == {"steps": [1000.0, 2000.0], "enemy_hit": [100.0, 300.0], "own_hit": [-250.0, 0.0]}
    assert at_steps(curve, [1000, 2000, 3000]) == {"enemy_hit@1K": 100.0, "enemy_hit@2K": 300.0,
                                                   "enemy_hit@3K": None}
