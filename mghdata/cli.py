"""The ``mghdata`` command: thin sub-commands over library functions.

User errors (:class:`~mghdata.errors.MghdataError`) print one line and exit 1;
Ctrl-C exits 130 after the command has closed its files; bugs keep their traceback.
"""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import click
import typer

from mghdata.errors import BadArgumentError, MghdataError

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode="markdown",
                  help="Offline-data-first toolkit for drone RL: record flights to MCAP, convert to LeRobot, "
                       "and work with the datasets.\n\nExample: `mghdata demo`")
dataset_app = typer.Typer(no_args_is_help=True, help="Operations on LeRobot datasets and MCAP flight logs.")
app.add_typer(dataset_app, name="dataset")
train_app = typer.Typer(no_args_is_help=True, help="Train stages; each writes a run folder.")
app.add_typer(train_app, name="train")
eval_app = typer.Typer(no_args_is_help=True, help="Evaluations; each writes report.html, metrics.json and PNGs.")
app.add_typer(eval_app, name="eval")

Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")]
Output = Annotated[Path, typer.Option("-o", "--output", help="Output path.")]


class Source(StrEnum):
    sim = "sim"


class Format(StrEnum):
    lerobot = "lerobot"
    mcap = "mcap"


def _camera_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadArgumentError(f"--camera-size must look like 320x240, got {text!r}") from None
    if w < 8 or h < 8:
        raise BadArgumentError(f"--camera-size {text} is too small (minimum 8x8)")
    return w, h


def _episodes(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadArgumentError(f"--episodes must be a comma-separated list of integers, got {text!r}") from None


def _print(summary: dict) -> None:
    typer.echo(json.dumps(summary, indent=2, default=str))


@app.command()
def record(
    output: Output,
    source: Annotated[Source, typer.Option(help="What flies: the built-in simulator.")] = Source.sim,
    pilot: Annotated[str, typer.Option(help="expert (scripted, human-like), random, or keyboard.")] = "expert",
    samples: Annotated[int | None, typer.Option(help="Stop after this many control steps (finishing the "
                                                     "episode).")] = None,
    episodes: Annotated[int | None, typer.Option(help="Stop after this many episodes.")] = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds of flight.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed: the same seed flies the same flights.")] = None,
    max_steps: Annotated[int, typer.Option(help="Episode time limit in control steps (0.2 s each).")] = 100,
    camera_size: Annotated[str, typer.Option(help="Simulated camera resolution WxH (the Tello's is "
                                                  "960x720).")] = "320x240",
    camera_fps: Annotated[float, typer.Option(help="Simulated camera rate; a multiple of the 5 Hz "
                                                   "control rate.")] = 15.0,
    wind: Annotated[float, typer.Option(help="Mean wind speed in m/s (simulator).")] = 0.0,
    gust: Annotated[float, typer.Option(help="Wind gust standard deviation in m/s (simulator).")] = 0.0,
    overwrite: Overwrite = False,
) -> None:
    """Fly episodes and record them to an MCAP flight log (viewable in Foxglove).

    Example: `mghdata record --source sim --pilot expert --samples 10000 --seed 1 -o flights/room.mcap`
    """
    from dataclasses import replace

    from mghdata.outputs import check_output, remove_path
    from mghdata.pilots import make_pilot
    from mghdata.recorder import RecordBudget
    from mghdata.recorder import record as run_record
    from mghdata.sim.quad import QuadSpec
    from mghdata.sim.room import CameraSpec
    from mghdata.vehicles.sim import SimConfig, SimQuad

    budget = RecordBudget(samples=samples, episodes=episodes, duration=duration, max_steps=max_steps)
    width, height = _camera_size(camera_size)
    try:
        config = SimConfig(quad=replace(QuadSpec(), wind_speed=wind, wind_gust=gust),
                           camera=CameraSpec(width, height), camera_fps=camera_fps,
                           realtime=pilot == "keyboard")  # a person flies at the speed of the clock
    except ValueError as exc:
        raise BadArgumentError(str(exc)) from None
    remove_path(check_output(output, overwrite))
    vehicle = SimQuad(config)
    summary = run_record(vehicle, make_pilot(pilot), output, budget, seed=seed, source=source.value)
    line = (f"{summary.episodes} episodes, {summary.samples} samples, success rate {summary.success_rate:.0%} "
            f"-> {summary.path}")
    if summary.interrupted:
        typer.echo(f"interrupted: {line} (closed cleanly)", err=True)
        raise typer.Exit(130)
    typer.echo(line)


@app.command()
def info(path: Annotated[Path, typer.Argument(help="An MCAP file or a LeRobot dataset folder.")],
         as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """Summarise a flight log or a dataset: episodes, samples, duration, success rate, topics.

    Example: `mghdata info flights/room.mcap`
    """
    from dataset_tools.info import format_info
    from dataset_tools.info import info as run_info

    summary = run_info(path)
    typer.echo(json.dumps(summary, indent=2, default=str) if as_json else format_info(summary))


@app.command()
def convert(
    path: Annotated[Path, typer.Argument(help="An MCAP flight log, or a LeRobot dataset folder.")],
    output: Output,
    to: Annotated[Format, typer.Option(help="Target format.")],
    image_size: Annotated[int, typer.Option(help="Training image size (square), MCAP -> LeRobot.")] = 64,
    episodes: Annotated[str | None, typer.Option(help="Only these episodes, e.g. 1,2 (LeRobot -> MCAP).")] = None,
    overwrite: Overwrite = False,
) -> None:
    """Convert a flight log to a LeRobot dataset, or a LeRobot dataset (any) back to MCAP.

    Examples:

    `mghdata convert flights/room.mcap --to lerobot --image-size 64 -o datasets/room`

    `mghdata convert datasets/room --to mcap -o back.mcap`
    """
    from mghdata.lerobot_bridge import lerobot_to_mcap, mcap_to_lerobot

    if to is Format.lerobot:
        if path.is_dir():
            raise BadArgumentError(f"{path}: is a folder; --to lerobot converts an MCAP flight log")
        summary = mcap_to_lerobot(path, output, image_size=image_size, overwrite=overwrite)
    else:
        if not path.is_dir():
            raise BadArgumentError(f"{path}: --to mcap converts a LeRobot dataset folder")
        summary = lerobot_to_mcap(path, output, episodes=_episodes(episodes), overwrite=overwrite)
    typer.echo(f"{summary.episodes} episodes, {summary.frames} frames -> {summary.path}")


@app.command()
def target(output: Output, pixels: Annotated[int, typer.Option(help="Image side in pixels.")] = 2000,
           overwrite: Overwrite = False) -> None:
    """Write the printable target marker (ArUco 4x4_50, id 0) as a PNG.

    Print it so the black square is 0.8 m high (or set the room's target size to match).

    Example: `mghdata target -o target.png`
    """
    import cv2

    from mghdata.outputs import check_output
    from mghdata.target import marker_image

    if pixels < 100:
        raise BadArgumentError("--pixels must be at least 100")
    check_output(output, overwrite)
    cv2.imwrite(str(output), cv2.cvtColor(marker_image(pixels), cv2.COLOR_RGB2BGR))
    typer.echo(f"target marker -> {output}")


@app.command()
def demo(
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the demo's files.")] = Path("demo"),
    samples: Annotated[int, typer.Option(help="Samples to record.")] = 2000,
    seed: Annotated[int, typer.Option(help="Seed of the flights.")] = 1,
    gan_epochs: Annotated[int, typer.Option(help="Epochs of world-model training.")] = 5,
    overwrite: Overwrite = False,
) -> None:
    """The main job end to end on the simulator: record, convert, summarise, train the world model, score it.

    Example: `mghdata demo -o demo --samples 2000`
    """
    from mghdata.demo import run_demo

    for line in run_demo(output, samples=samples, seed=seed, overwrite=overwrite, gan_epochs=gan_epochs):
        typer.echo(line)


@dataset_app.command("info")
def dataset_info(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP file.")]) -> None:
    """Same as `mghdata info`. Example: `mghdata dataset info datasets/room`"""
    info(path)


@dataset_app.command()
def validate(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP file.")]) -> None:
    """Structural checks; names each failure and exits 1 if any.

    Example: `mghdata dataset validate datasets/room`
    """
    from dataset_tools.validate import validate as run_validate

    problems = run_validate(path)
    for problem in problems:
        typer.echo(f"{path}: {problem}", err=True)
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{path}: valid")


@dataset_app.command()
def subsample(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
              samples: Annotated[int, typer.Option(help="Samples (transitions) to keep, by whole episodes.")],
              seed: Annotated[int, typer.Option(help="Seed of the episode draw.")] = 0,
              overwrite: Overwrite = False) -> None:
    """Keep about N samples in whole, randomly drawn episodes (never more than N).

    Example: `mghdata dataset subsample datasets/room --samples 2000 -o datasets/room-2k`
    """
    from dataset_tools.subsample import subsample as run

    _print(run(path, output, samples=samples, seed=seed, overwrite=overwrite))


@dataset_app.command()
def split(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
          val: Annotated[float, typer.Option(help="Fraction of episodes for validation.")] = 0.2,
          seed: Annotated[int, typer.Option(help="Seed of the episode draw.")] = 0,
          overwrite: Overwrite = False) -> None:
    """Split by episode into OUTPUT/train and OUTPUT/val.

    Example: `mghdata dataset split datasets/room --val 0.2 -o datasets/room-split`
    """
    from dataset_tools.split import split as run

    _print(run(path, output, val_fraction=val, seed=seed, overwrite=overwrite))


@dataset_app.command()
def merge(paths: Annotated[list[Path], typer.Argument(help="Two or more LeRobot dataset folders.")], output: Output,
          overwrite: Overwrite = False) -> None:
    """Merge datasets with the same features.

    Example: `mghdata dataset merge datasets/a datasets/b -o datasets/ab`
    """
    from dataset_tools.merge import merge as run

    _print(run(paths, output, overwrite=overwrite))


@dataset_app.command()
def relabel(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP flight log.")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Recompute target labels and rewards with the ArUco detector.

    Example: `mghdata dataset relabel flights/room.mcap -o flights/room-relabelled.mcap`
    """
    from dataset_tools.relabel import relabel as run

    _print(run(path, output, overwrite=overwrite))


@dataset_app.command()
def recover(path: Annotated[Path, typer.Argument(help="An MCAP file cut short (e.g. by kill -9).")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Salvage every complete chunk of a damaged recording into a valid MCAP.

    Example: `mghdata dataset recover flights/crashed.mcap -o flights/recovered.mcap`
    """
    from dataset_tools.recover import recover as run

    _print(run(path, output, overwrite=overwrite))


@train_app.command("gan")
def train_gan(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset of QuadRoom transitions.")],
    output: Output,
    model: Annotated[str | None, typer.Option(help="gan (adversarial + regression; default) or mse "
                                                   "(regression only).")] = None,
    steps: Annotated[int | None, typer.Option(help="Epochs over the training transitions [default: 20].")] = None,
    batch_size: Annotated[int | None, typer.Option(help="Minibatch size [default: 64].")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of GanConfig fields; flags override it.")] = None,
    device: Annotated[str | None, typer.Option(help="auto, cpu or cuda [default: auto].")] = None,
    overwrite: Overwrite = False,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in OUTPUT from its checkpoint.")] = False,
) -> None:
    """Fit the conditional-GAN world model (or the MSE baseline) on logged transitions.

    Example: `mghdata train gan --dataset datasets/room-8k -o runs/gan-8k`
    """
    import yaml

    from train.gan import GanConfig, train

    fields = {}
    if config is not None:
        try:
            fields = yaml.safe_load(config.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise BadArgumentError(f"{config}: unreadable config ({exc.__class__.__name__})") from None
    flags = {"model": model, "epochs": steps, "batch_size": batch_size, "seed": seed, "device": device}
    given = {k: v for k, v in flags.items() if v is not None}
    try:
        cfg = GanConfig(**{**{k: v for k, v in fields.items() if k in GanConfig.__dataclass_fields__}, **given,
                           "dataset": str(dataset), "output": str(output)})
    except TypeError as exc:
        raise BadArgumentError(f"bad config: {exc}") from None
    run = train(cfg, overwrite=overwrite, resume=resume)
    figures = json.loads((run / "fidelity.json").read_text())
    h = figures["homography"]
    error = "n/a (no scorable pair)" if h["error_mean"] is None else f"{h['error_mean']:.3f} ± {h['error_std']:.3f}"
    typer.echo(f"{run}: homography error {error}, PSNR {figures['psnr']:.1f} dB (held-out episodes)")


@eval_app.command("homography")
def eval_homography_command(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset to score on (held-out data).")],
    output: Output,
    world_model: Annotated[list[Path] | None, typer.Option(help="World-model run(s) to score.")] = None,
    study: Annotated[str | None, typer.Option(help="Sizes for the RQ3 study, e.g. 2000,5000,8000,10000.")] = None,
    val: Annotated[Path | None, typer.Option(help="Study only: held-out dataset (default: 15% of DATASET).")] = None,
    steps: Annotated[int, typer.Option(help="Study only: training epochs per model.")] = 20,
    pairs: Annotated[int, typer.Option(help="Transitions to score per model.")] = 500,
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
    from eval.world_model import eval_homography
    from eval.world_model import study as run_study

    cfg = HomographyConfig(tau=tau, min_inliers=min_inliers, upscale=upscale)
    if study is not None:
        metrics = run_study(dataset, output, _episodes(study) or [], val=val, epochs=steps, pairs=pairs,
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


def main() -> None:
    """Entry point: one line for user errors, 130 for Ctrl-C, tracebacks only for bugs."""
    import os

    # lerobot's dataset edits print tqdm bars per file; our commands show their own.
    os.environ.setdefault("TQDM_DISABLE", "1")
    import cv2

    cv2.setNumThreads(1)  # OpenCV's thread pool only costs on the small images the simulator renders
    try:
        code = app(standalone_mode=False)
    except MghdataError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except (KeyboardInterrupt, click.exceptions.Abort):
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
