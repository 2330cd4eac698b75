"""``mghdata eval ...``: policy, study, coverage, tactical and homography reports, and ``mghdata demo``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mghdata.cli.app import Output, Overwrite, app, eval_app, int_list
from mghdata.cli.options import checked
from mghdata.errors import BadArgumentError
from mghdata.schema import NON_NEGATIVE, POSITIVE


@eval_app.command("policy")
@checked()
def eval_policy_command(
    run: Annotated[Path, typer.Argument(help="A `train ddpg` run folder or policy .safetensors file.")],
    episodes: Annotated[int, typer.Option(help="Held-out QuadRoom episodes to fly."), POSITIVE] = 50,
    env: Annotated[str, typer.Option(help="Evaluation env (QuadRoom, the only goal task so far).")] = "QuadRoom",
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Folder for metrics.json.")] = None,
) -> None:
    """Fly a trained policy on held-out QuadRoom seeds: success, collision and time to target.

    Example: `mghdata eval policy runs/mgh-10k --episodes 50`
    """
    from eval.policy import eval_policy

    if env.lower() not in ("quadroom", "mghdata/quadroom-v0"):
        raise BadArgumentError(f"--env {env!r}: policies of `train ddpg` fly QuadRoom")
    r = eval_policy(run, episodes, output)
    time_s = "n/a" if r["time_to_target_s"] is None else f"{r['time_to_target_s']:.1f} s"
    typer.echo(f"{run}: success {r['success_rate']:.0%}, collision {r['collision_rate']:.0%}, timeout "
               f"{r['timeout_rate']:.0%}, mean time to target {time_s} ({r['episodes']} episodes)")


@eval_app.command("study")
@checked("train.mgh:MghConfig")
def eval_study(
    dataset: Annotated[Path, typer.Option(help="The full expert dataset (subsets are drawn from it).")],
    output: Output,
    rq1: Annotated[bool, typer.Option("--rq1", help="MGH with each of --sizes expert samples.")] = False,
    rq2: Annotated[bool, typer.Option("--rq2", help="ddpg, ddpg-her, ddpg-gan and mgh at the largest size.")]
    = False,
    sizes: Annotated[str, typer.Option(help="Expert-data sizes, comma-separated (the paper's by default).")]
    = "2000,5000,8000,10000",
    seeds: Annotated[int, typer.Option(help="Seeds per setting."), POSITIVE] = 3,
    real_samples: Annotated[int, typer.Option(help="Real samples each run flies.")] = 10_000,
    work: Annotated[Path | None, typer.Option(help="Folder with data-N / gan-N (e.g. an `eval homography "
                                                   "--study` work folder) to reuse (default: OUTPUT/work).")] = None,
    jobs: Annotated[int, typer.Option(help="Runs at once (one process each)."), POSITIVE] = 2,
    gan_epochs: Annotated[int, typer.Option(help="Epochs of each world model made here (as `train gan --steps`)."),
                          POSITIVE] = 20,
    config: Annotated[Path | None, typer.Option(help="YAML file of `train ddpg` settings for every run (e.g. "
                                                     "`policy_average: 0.002`); the study's own (dataset, variant, "
                                                     "world model, real samples, seed, threads) are kept.")] = None,
) -> None:
    """The paper's RQ1 (Figure 3) and RQ2 (Figure 4): success vs real samples, mean ± std over seeds.

    Finished runs in OUTPUT/runs are reused, so an interrupted study resumes (and a study with another
    --config needs another OUTPUT).

    Example: `mghdata eval study --dataset datasets/room --rq1 --rq2 --seeds 3 -o reports/mgh-study`;
    `--rq2 --sizes 2000` compares the four variants with scarce expert data.
    """
    from eval.studies.mgh import STUDY_FIELDS, study
    from mghdata.cli.options import build_config, read_config
    from train.mgh import MghConfig

    sizes_list = int_list(sizes, "--sizes")
    if not sizes_list or min(sizes_list) < 1:
        raise BadArgumentError(f"--sizes must list positive sample counts, got {sizes!r}")
    overrides = {k: v for k, v in read_config(MghConfig, config).items() if k not in STUDY_FIELDS}
    build_config(MghConfig, None, overrides, dataset=str(dataset), output=str(output), variant="ddpg")  # checks them
    output.mkdir(parents=True, exist_ok=True)
    metrics = study(dataset, output, rq1, rq2, seeds, sizes=tuple(sizes_list), work=work, real_samples=real_samples,
                    gan_epochs=gan_epochs, jobs=jobs, overrides=overrides)
    for key in ("rq1", "rq2"):
        for g in metrics.get(key, []):
            typer.echo(f"{key} {g['label']:>10}: final success {g['final_success']:.0%} ± "
                       f"{g['final_success_std']:.0%}, converged {g['converged_runs']}, "
                       f"samples to convergence {g['samples_to_convergence']}")
    typer.echo(f"report: {output / 'report.html'}")


@eval_app.command("coverage")
@checked()
def eval_coverage_command(
    runs: Annotated[list[Path] | None, typer.Argument(help="Coverage training runs (one per seed and algorithm).")]
    = None,
    output: Output = Path("reports/coverage"),
    baselines: Annotated[str, typer.Option(help="Comma-separated: gradient (the paper's greedy), oracle (sees "
                                                "the users' next positions), static, random; '' for none.")]
    = "gradient,oracle,static,random",
    baseline_runs: Annotated[int, typer.Option(help="Test flights of each baseline (shadowing seeds; static "
                                                    "flies once)."), POSITIVE] = 10,
    preset: Annotated[str, typer.Option(help="Baselines alone: the environment (li2019 or dissertation); with "
                                             "runs, theirs.")] = "li2019",
    warmup_steps: Annotated[int, typer.Option(help="Unscored steps after the reset."), NON_NEGATIVE] = 500,
    test_steps: Annotated[int, typer.Option(help="Scored steps."), POSITIVE] = 2000,
    overwrite: Overwrite = False,
) -> None:
    """Fly every checkpoint of each run, and the baselines, on the test protocol (one fixed user trace, warm-up,
    scored steps, deterministic actions); SINR CDFs, outages, training curves and times.

    Example: `mghdata eval coverage runs/a2c-cov runs/a3c-cov runs/adqn-cov -o reports/coverage`
    """
    from eval.coverage import eval_coverage

    names = tuple(b.strip() for b in baselines.split(",") if b.strip())
    if not runs and not names:
        raise BadArgumentError("nothing to evaluate: give runs, or --baselines")
    metrics = eval_coverage(runs or [], output, names, baseline_runs, {"preset": preset}, warmup_steps, test_steps,
                            overwrite=overwrite)
    for row in metrics["table"]:
        typer.echo(f"{row['algorithm']:>8}: median SINR {row['median_sinr_db']:6.2f} ± "
                   f"{row['median_sinr_db_std']:.2f} dB, outage {row['outage_share']:.0%} ({row['seeds']} seeds)")
    typer.echo(f"-> {output / 'report.html'}")


@eval_app.command("tactical")
@checked()
def eval_tactical_command(
    runs: Annotated[list[Path], typer.Argument(help="`train bc` / `train ppo` run folders.")],
    output: Output = Path("reports/cgf"),
    episodes: Annotated[int, typer.Option(help="Held-out engagements per run and baseline."), POSITIVE] = 100,
    deterministic: Annotated[bool, typer.Option("--deterministic", help="Fly mean manoeuvres and the most "
                                                                        "likely tactical actions.")] = False,
    smoothing: Annotated[int, typer.Option(help="Episodes in the training curves' moving average."), POSITIVE] = 20,
    overwrite: Overwrite = False,
) -> None:
    """Fly BC and PPO runs against the rule-based F-16s' figures; curves as the paper's Figures 5-8.

    Example: `mghdata eval tactical runs/ppo-a2g-bc runs/ppo-a2g runs/bc-a2g -o reports/cgf`
    """
    from eval.tactical import eval_tactical

    metrics = eval_tactical(runs, output, episodes, smoothing=smoothing, deterministic=deterministic,
                            overwrite=overwrite)
    for scenario, base in metrics["baselines"].items():
        typer.echo(f"{scenario}: rules enemy hit {base['rules']['enemy_hit']:.0f}, random "
                   f"{base['random']['enemy_hit']:.0f}")
    for r in metrics["runs"]:
        typer.echo(f"{r['run']} ({r['stage']}, {r['scenario']}): enemy hit {r['enemy_hit']:.0f} ± "
                   f"{r['enemy_hit_std']:.0f}, own hit {r['own_hit']:.0f}, win rate {r['win_rate']:.0%}")
    typer.echo(f"-> {Path(output) / 'report.html'}")


@eval_app.command("homography")
@checked("eval.homography:HomographyConfig")
def eval_homography_command(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset to score on (held-out data).")],
    output: Output,
    world_model: Annotated[list[Path] | None, typer.Option(help="World-model run(s) to score.")] = None,
    study: Annotated[str | None, typer.Option(help="Sizes for the RQ3 study, e.g. 2000,5000,8000,10000.")] = None,
    val: Annotated[Path | None, typer.Option(help="Study only: held-out dataset (default: 15% of DATASET).")] = None,
    steps: Annotated[int, typer.Option(help="Study only: training epochs per model."), POSITIVE] = 20,
    pairs: Annotated[int, typer.Option(help="Transitions to score per model."), POSITIVE] = 500,
    tau: Annotated[float, typer.Option(help="Reprojection error (pixels) that counts as completely wrong.")] = 3.0,
    min_inliers: Annotated[int, typer.Option(help="Inliers a homography needs to count.")] = 10,
    upscale: Annotated[int, typer.Option(help="Upscale frames before SIFT (2 or 4 for low-texture footage).")] = 1,
    overwrite: Overwrite = False,
) -> None:
    """Homography similarity of world models (the paper's RQ3), with PSNR, SSIM, state error and drift.

    Examples:

    `mghdata eval homography --world-model runs/gan-8k --dataset datasets/room-val -o reports/gan-8k`

    `mghdata eval homography --study 2000,5000,8000,10000 --dataset datasets/room -o reports/rq3`
    """
    from eval.homography import HomographyConfig
    from eval.studies.rq3 import study as run_study
    from eval.world_model import eval_homography

    cfg = HomographyConfig(tau=tau, min_inliers=min_inliers, upscale=upscale)
    if study is not None:
        metrics = run_study(dataset, output, int_list(study, "--study") or [], val=val, epochs=steps, pairs=pairs,
                            overwrite=overwrite)
        for row in metrics["rows"]:
            h = row["homography"]
            typer.echo(f"{row['model']:>4} {row['size']:>6}: error {h['error_mean']:.3f} ± {h['error_std']:.3f}")
    else:
        if not world_model:
            raise BadArgumentError("give --world-model RUN (one or more) or --study SIZES")
        metrics = eval_homography(world_model, dataset, output, pairs=pairs, cfg=cfg, overwrite=overwrite)
        for name, figures in metrics["models"].items():
            h = figures["homography"]
            typer.echo(f"{name}: error {h['error_mean']:.3f} ± {h['error_std']:.3f} over {h['scored']} pairs "
                       f"({h['generated_failed']} failed, {h['real_unscorable']} unscorable)")
    typer.echo(f"report -> {Path(output) / 'report.html'}")



@app.command()
@checked("train.mgh:MghConfig")
def demo(
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the demo's files.")] = Path("demo"),
    samples: Annotated[int, typer.Option(help="Samples to record."), POSITIVE] = 2000,
    seed: Annotated[int, typer.Option(help="Seed of the flights.")] = 1,
    gan_epochs: Annotated[int, typer.Option(help="Epochs of world-model training."), POSITIVE] = 5,
    real_samples: Annotated[int, typer.Option(help="Real samples MGH flies while training.")] = 1000,
    overwrite: Overwrite = False,
) -> None:
    """The main job end to end on the simulator: record, convert, summarise, train the world model, score it,
    train MGH on the data and the model, fly the policy.

    Example: `mghdata demo -o demo --samples 2000`
    """
    from mghdata.cli.demo import run_demo

    for line in run_demo(output, samples=samples, seed=seed, overwrite=overwrite, gan_epochs=gan_epochs,
                         real_samples=real_samples):
        typer.echo(line)
