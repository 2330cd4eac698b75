"""``mghdata info``, ``mghdata convert`` and ``mghdata dataset ...``: thin commands over :mod:`dataset_tools` and
the MCAP <-> LeRobot bridge."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from mghdata.cli.app import Output, Overwrite, app, dataset_app, int_list, print_json
from mghdata.cli.options import checked
from mghdata.errors import BadArgumentError
from mghdata.schema import SEED


class Format(StrEnum):
    lerobot = "lerobot"
    mcap = "mcap"
    acmi = "acmi"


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
    path: Annotated[Path, typer.Argument(help="An MCAP flight log, a LeRobot dataset folder, or a MAVLink "
                                              "telemetry log (.tlog).")],
    output: Output,
    to: Annotated[Format, typer.Option(help="Target format.")],
    image_size: Annotated[int, typer.Option(help="Training image size (square), MCAP -> LeRobot.")] = 64,
    episodes: Annotated[str | None, typer.Option(help="Only these episodes, e.g. 1,2 (LeRobot -> MCAP); the one "
                                                      "episode to write (--to acmi; default: the first).")] = None,
    overwrite: Overwrite = False,
) -> None:
    """Convert a flight log to a LeRobot dataset, a LeRobot dataset (any) back to MCAP, a MAVLink .tlog to MCAP,
    or a tactical log's engagement to a Tacview ACMI file (one episode per file).

    Examples:

    `mghdata convert flights/room.mcap --to lerobot --image-size 64 -o datasets/room`

    `mghdata convert datasets/room --to mcap -o back.mcap`

    `mghdata convert flight.tlog --to mcap -o flights/flight.mcap`

    `mghdata convert flights/cgf.mcap --to acmi --episodes 3 -o cgf-3.acmi`
    """
    if path.suffix.lower() == ".tlog":
        from mghdata.log.tlog import import_tlog

        if to is not Format.mcap:
            raise BadArgumentError(f"{path}: a .tlog converts --to mcap")
        tlog = import_tlog(path, output, overwrite=overwrite)
        cut = ", ends mid-record" if tlog.truncated else ""
        typer.echo(f"{tlog.messages:,} MAVLink messages of {len(tlog.counts)} types, {tlog.poses:,} poses, "
                   f"{tlog.events} events, {tlog.duration_s:.0f} s; {tlog.skipped_bytes:,} bytes skipped{cut} "
                   f"-> {tlog.path}")
        return
    if to is Format.acmi:
        from mghdata.tactical.acmi import tactical_to_acmi

        chosen = int_list(episodes, "--episodes")
        if path.is_dir() or (chosen is not None and len(chosen) != 1):
            raise BadArgumentError(f"{path}: --to acmi writes one episode of a tactical MCAP log (--episodes N)")
        acmi = tactical_to_acmi(path, output, episode=chosen[0] if chosen else None, overwrite=overwrite)
        typer.echo(f"episode {acmi.episode} ({acmi.outcome}; the log has {len(acmi.episodes)}), {acmi.frames} frames "
                   f"over {acmi.duration_s:.0f} s, {acmi.objects} aircraft and ground units, {acmi.missiles} missiles, "
                   f"{len(acmi.destroyed)} destroyed -> {acmi.path}")
        return
    from mghdata.lerobot.bridge import lerobot_to_mcap, mcap_to_lerobot

    if to is Format.lerobot:
        if path.is_dir():
            raise BadArgumentError(f"{path}: is a folder; --to lerobot converts an MCAP flight log")
        summary = mcap_to_lerobot(path, output, image_size=image_size, overwrite=overwrite)
    else:
        if not path.is_dir():
            raise BadArgumentError(f"{path}: --to mcap converts a LeRobot dataset folder")
        summary = lerobot_to_mcap(path, output, episodes=int_list(episodes, "--episodes"), overwrite=overwrite)
    typer.echo(f"{summary.episodes} episodes, {summary.frames} frames -> {summary.path}")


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
@checked()
def subsample(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
              samples: Annotated[int, typer.Option(help="Samples (transitions) to keep, by whole episodes.")],
              seed: Annotated[int, typer.Option(help="Seed of the episode draw."), SEED] = 0,
              overwrite: Overwrite = False) -> None:
    """Keep about N samples in whole, randomly drawn episodes (never more than N).

    Example: `mghdata dataset subsample datasets/room --samples 2000 -o datasets/room-2k`
    """
    from dataset_tools.subsample import subsample as run

    print_json(run(path, output, samples=samples, seed=seed, overwrite=overwrite))


@dataset_app.command()
@checked()
def split(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
          val: Annotated[float, typer.Option(help="Fraction of episodes for validation.")] = 0.2,
          seed: Annotated[int, typer.Option(help="Seed of the episode draw."), SEED] = 0,
          overwrite: Overwrite = False) -> None:
    """Split by episode into OUTPUT/train and OUTPUT/val.

    Example: `mghdata dataset split datasets/room --val 0.2 -o datasets/room-split`
    """
    from dataset_tools.split import split as run

    print_json(run(path, output, val_fraction=val, seed=seed, overwrite=overwrite))


@dataset_app.command()
def merge(paths: Annotated[list[Path], typer.Argument(help="Two or more LeRobot dataset folders.")], output: Output,
          overwrite: Overwrite = False) -> None:
    """Merge datasets with the same features.

    Example: `mghdata dataset merge datasets/a datasets/b -o datasets/ab`
    """
    from dataset_tools.merge import merge as run

    print_json(run(paths, output, overwrite=overwrite))


@dataset_app.command()
def relabel(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP flight log.")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Recompute target labels and rewards with the ArUco detector.

    Example: `mghdata dataset relabel flights/room.mcap -o flights/room-relabelled.mcap`
    """
    from dataset_tools.relabel import relabel as run

    print_json(run(path, output, overwrite=overwrite))


@dataset_app.command()
def recover(path: Annotated[Path, typer.Argument(help="An MCAP file cut short (e.g. by kill -9).")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Salvage every complete chunk of a damaged recording into a valid MCAP.

    Example: `mghdata dataset recover flights/crashed.mcap -o flights/recovered.mcap`
    """
    from dataset_tools.recover import recover as run

    print_json(run(path, output, overwrite=overwrite))
