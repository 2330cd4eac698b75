"""``mghdata train ...``: one command per stage, its options derived from the stage's config dataclass
(:mod:`mghdata.cli.options`); each trains a run folder and prints its headline figures."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import typer

from mghdata.cli.options import Flag, stage_command
from train.bc import BCConfig
from train.discrete import RLConfig
from train.gan import GanConfig
from train.mgh import MghConfig
from train.ppo import PPOConfig

SHARED = [Flag("seed"), Flag("device")]
stages = typer.Typer()
"""The commands ``mghdata train`` lists (:class:`mghdata.cli.app.TrainStages` loads this module on demand)."""


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


def _gan(cfg: GanConfig, overwrite: bool, resume: bool) -> None:
    from eval.world_model import score_run
    from train.gan import train

    run = train(cfg, overwrite=overwrite, resume=resume)
    h = score_run(run)["homography"]
    error = "n/a (no scorable pair)" if h["error_mean"] is None else f"{h['error_mean']:.3f} ± {h['error_std']:.3f}"
    psnr = json.loads((run / "fidelity.json").read_text())["psnr"]
    typer.echo(f"{run}: homography error {error}, PSNR {psnr:.1f} dB (held-out episodes)")


def _ddpg(cfg: MghConfig, overwrite: bool, resume: bool) -> None:
    from train.mgh import train

    run = train(cfg, overwrite=overwrite, resume=resume)
    summary = _summary(run)
    final, reached = summary["final"], summary["convergence"]["samples_to_convergence"]
    typer.echo(f"{run}: {summary['real_samples']} real samples, final success {final['success_rate']:.0%} on "
               f"{final['episodes']} held-out episodes; converged at "
               f"{'never' if reached is None else f'{reached} real samples'} "
               f"(threshold {summary['convergence']['threshold']:.0%})")


def _discrete(cfg: RLConfig, overwrite: bool, resume: bool) -> None:
    run = importlib.import_module(f"train.{cfg.algo}").train(cfg, overwrite=overwrite, resume=resume)
    s = _summary(run)
    typer.echo(f"{run}: {s['episodes']} episodes in {s['wall_time_s']:.0f} s, moving-average return "
               f"{s['final_moving_average']:.2f}")


def _bc(cfg: BCConfig, overwrite: bool, resume: bool) -> None:
    from train.bc import train

    run = train(cfg, overwrite=overwrite, resume=resume)
    s = _summary(run)
    names = ["tactical"] if cfg.heads == "hybrid" else ["self", "fire", "message"]
    accuracy = ", ".join(f"{name} {s[f'val_head{i}_accuracy']:.1%}" for i, name in enumerate(names)
                         if f"val_head{i}_accuracy" in s)
    typer.echo(f"{run}: {s['samples']} samples, best epoch {s['best_epoch']}; held-out accuracy {accuracy or 'n/a'}, "
               f"manoeuvre MSE {s.get('val_manoeuvre_mse', float('nan')):.4f}")


def _ppo(cfg: PPOConfig, overwrite: bool, resume: bool) -> None:
    from train.ppo import train

    run = train(cfg, overwrite=overwrite, resume=resume)
    s = _summary(run)
    figures = (f"enemy hit {s['final_enemy_hit']:.0f}, own hit {s['final_own_hit']:.0f}, win rate "
               f"{s['final_win_rate']:.0%}" if "final_enemy_hit" in s else f"return {s.get('final_return', 0):.1f}")
    typer.echo(f"{run}: {s['steps']} agent-steps in {s['wall_time_s']:.0f} s ({s['agent_steps_per_s']:,.0f}/s); "
               f"last {cfg.smoothing} episodes: {figures}")


stages.command("gan")(stage_command(
    GanConfig, [Flag("dataset", required=True), Flag("model"), Flag("epochs", ("--steps",)), Flag("batch_size"),
                Flag("previous_action"), *SHARED], _gan,
    "Fit the conditional-GAN world model (or the MSE baseline) on logged transitions; `--steps` counts epochs.\n\n"
    "Example: `mghdata train gan --dataset datasets/room-8k -o runs/gan-8k`"))

stages.command("ddpg")(stage_command(
    MghConfig, [Flag("dataset", required=True), Flag("variant"), Flag("world_model"),
                Flag("real_samples", ("--real-samples", "--steps")), Flag("offline", ("--offline/--online",)),
                Flag("horizon"), Flag("eval_every"), Flag("eval_episodes"), *SHARED], _ddpg,
    "Model-based DDPG with HER and GAN transitions (the paper's Algorithm 2), or a baseline variant; `--steps` "
    "counts real samples.\n\nExamples:\n\n"
    "`mghdata train ddpg --variant mgh --dataset datasets/room-8k --world-model runs/gan-8k -o runs/mgh-8k`\n\n"
    "`mghdata train ddpg --variant ddpg-her --dataset datasets/room-8k -o runs/her-8k`"))

_DISCRETE = {
    "a2c": ("Synchronous advantage actor-critic: one coordinator steps --workers envs and makes one update "
            "from all of them.", "mghdata train a2c --env coverage --uavs 4 -o runs/a2c-cov"),
    "a3c": ("Asynchronous advantage actor-critic: --workers concurrent workers push gradients to one shared "
            "model (threads, or Ray actors with --backend ray / --ray-address).",
            "mghdata train a3c --env coverage --workers 16 -o runs/a3c-cov"),
    "adqn": ("Asynchronous double-DQN: concurrent epsilon-greedy workers, a shared Q network and its target "
             "network (eq. 3.5).", "mghdata train adqn --env coverage --workers 16 -o runs/adqn-cov"),
}
for _algo, (_text, _example) in _DISCRETE.items():
    stages.command(_algo)(stage_command(
        RLConfig, [Flag("env"), Flag("preset"), Flag("uavs"), Flag("reward"),
                   Flag("episodes", ("--steps", "--episodes")), Flag("workers"), Flag("lr"),
                   Flag("lr_schedule"), Flag("gamma"),
                   Flag("update_every"), Flag("entropy_coef"), Flag("factored", ("--factored/--joint",)),
                   Flag("encoder"), Flag("dueling", ("--dueling",)), Flag("q_target"), Flag("advantage_learning"),
                   Flag("average_policy"), Flag("backend"), Flag("ray_address"), *SHARED],
        _discrete, f"{_text} `--steps` counts episodes, all workers together; defaults are the dissertation's "
                   f"Table 5.1.\n\nExample: `{_example}`",
        fixed=lambda values, algo=_algo: {"algo": algo}))

stages.command("bc")(stage_command(
    BCConfig, [Flag("dataset", required=True), Flag("heads"), Flag("epochs", ("--epochs", "--steps")),
               Flag("val_fraction"), *SHARED], _bc,
    "Behaviour-clone the rule-based CGF logs into the PPO actor (the start of `train ppo --init`); `--steps` "
    "counts epochs.\n\nExample: `mghdata train bc --dataset datasets/cgf-a2g --heads four-worker -o runs/bc-a2g`"))

stages.command("ppo")(stage_command(
    PPOConfig, [Flag("scenario"), Flag("env"), Flag("algo"), Flag("steps"), Flag("init"), Flag("epochs"),
                Flag("workers"), Flag("ray_address"), Flag("num_envs"), Flag("critic"),
                Flag("shared", ("--shared/--per-agent",)),
                Flag("random_start", ("--random-start/--constant-start",)), Flag("wandb", ("--wandb",)), *SHARED],
    _ppo,
    "Hybrid or four-worker PPO on a tactical scenario, from scratch or from a BC/PPO policy (--init); `--steps` "
    "counts agent-steps. Defaults are the paper's §5.2.\n\nExamples:\n\n"
    "`mghdata train ppo --scenario a2g-3v2 --algo four-worker --init runs/bc-a2g -o runs/ppo-a2g-bc`\n\n"
    "`mghdata train ppo --scenario a2a-3v3 --algo hybrid --init runs/ppo-a2g -o runs/ppo-a2a-transfer`\n\n"
    "`mghdata train ppo --scenario a2g-3v2 --workers 2 -o runs/ppo-a2g`",
    fixed=lambda values: {"scenario": None} if values.get("env") and not values.get("scenario") else {}))
