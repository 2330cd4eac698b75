"""``mghdata foxglove-layout``: write the Foxglove layout shipped for a kind of log."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

import typer

from mghdata.cli.app import Output, Overwrite, app
from mghdata.log.foxglove import LAYOUT_KINDS, layout, layout_topics, write_layout

LogKind = StrEnum("LogKind", {k: k for k in LAYOUT_KINDS})


@app.command("foxglove-layout")
def foxglove_layout(kind: Annotated[LogKind, typer.Option(help="The kind of log: flight (record --source "
                                                                "sim|tello|mavlink), tactical or coverage.")],
                    output: Output, overwrite: Overwrite = False) -> None:
    """Write a Foxglove layout (3D, Image, Plot and Raw Messages panels) for a kind of log.

    In Foxglove: open the .mcap, then Layouts > Import from file > the written layout.json.

    Example: `mghdata foxglove-layout --kind tactical -o tactical-layout.json`
    """
    path = write_layout(kind.value, output, overwrite=overwrite)
    topics = sorted(set().union(*layout_topics(layout(kind.value)).values()))
    typer.echo(f"{kind.value} layout, topics {', '.join(topics)} -> {path}")
