"""The ``mghdata`` command's typer apps and the small parsers its sub-commands share."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from typer import _click as click  # typer vendors its own click: the `click` package's classes are not these
from typer.core import TyperGroup

from mghdata.errors import BadArgumentError

TRAIN_STAGES = ("gan", "ddpg", "a2c", "a3c", "adqn", "bc", "ppo")


class TrainStages(TyperGroup):
    """``mghdata train``'s sub-commands, built from the stages' configs only when a train command is asked for:
    the stages import torch, which other commands (``info``, ``convert``) need not wait for."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(TRAIN_STAGES)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        from mghdata.cli.train import stages

        return typer.main.get_group(stages).get_command(ctx, name)

# No rich traceback boxes: mghdata.cli.main reports every failure itself (a bug as a plain traceback).
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode="markdown",
                  pretty_exceptions_enable=False,
                  help="Offline-data-first toolkit for drone RL: record flights to MCAP, convert to LeRobot, "
                       "and work with the datasets.\n\nExample: `mghdata demo`")
dataset_app = typer.Typer(no_args_is_help=True, help="Operations on LeRobot datasets and MCAP flight logs.")
train_app = typer.Typer(cls=TrainStages, no_args_is_help=True, help="Train stages; each writes a run folder.")
eval_app = typer.Typer(no_args_is_help=True, help="Evaluations; each writes report.html and metrics.json.")
sim_app = typer.Typer(no_args_is_help=True, help="Run a simulator directly and watch it.")
emulate_app = typer.Typer(no_args_is_help=True, help="A real vehicle's wire protocol on this machine, flown by the "
                                                     "simulator.")
for _name, _sub in (("dataset", dataset_app), ("train", train_app), ("eval", eval_app), ("sim", sim_app),
                    ("emulate", emulate_app)):
    app.add_typer(_sub, name=_name)

Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")]
Output = Annotated[Path, typer.Option("-o", "--output", help="Output path.")]


MAX_IMAGE_SIDE = 65_500
"""The largest side a JPEG (the logs' frames) can have."""


def camera_size(text: str) -> tuple[int, int]:
    """``"320x240"`` -> ``(320, 240)``, bounded below (8x8), by JPEG's largest side and by the frame's share of
    this machine's memory; a user error names the option and the limit."""
    from mghdata.schema import check_fits

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadArgumentError(f"--camera-size must look like 320x240, got {text!r}") from None
    if w < 8 or h < 8:
        raise BadArgumentError(f"--camera-size {text} is too small (minimum 8x8)")
    if max(w, h) > MAX_IMAGE_SIDE:
        raise BadArgumentError(f"--camera-size {text} is too large: a side is at most {MAX_IMAGE_SIDE:,} pixels "
                               "(JPEG's limit)")
    check_fits(3 * w * h, f"--camera-size {text}")  # an RGB frame
    return w, h


def int_list(text: str | None, option: str) -> list[int] | None:
    """``"2000,5000"`` -> ``[2000, 5000]``; a user error names the option."""
    if text is None:
        return None
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadArgumentError(f"{option} must be a comma-separated list of integers, got {text!r}") from None


def print_json(summary: dict) -> None:
    typer.echo(json.dumps(summary, indent=2, default=str))


def finish_recording(line: str, interrupted: bool) -> None:
    """The last line of a recording; Ctrl-C exits 130 after the file was closed cleanly."""
    if interrupted:
        typer.echo(f"interrupted: {line} (closed cleanly)", err=True)
        raise typer.Exit(130)
    typer.echo(line)
