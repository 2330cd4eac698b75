"""The ``mghdata`` command: thin sub-commands over library functions, one module per group.

:mod:`~mghdata.cli.record` (record, target), :mod:`~mghdata.cli.dataset` (info, convert, dataset ...),
:mod:`~mghdata.cli.train` (train ..., options derived from the stages' configs by :mod:`~mghdata.cli.options`),
:mod:`~mghdata.cli.eval` (eval ..., demo) and :mod:`~mghdata.cli.sim` (sim, emulate). The only part of
``mghdata`` that imports ``train`` and ``eval``.

User errors (:class:`~mghdata.errors.MghdataError`) print one line and exit 1;
Ctrl-C exits 130 after the command has closed its files; bugs keep their traceback.
"""

from __future__ import annotations

import sys

import click
import typer

from mghdata.cli import dataset, record, sim  # noqa: F401  (each registers its commands; train on demand)
from mghdata.cli import eval as eval_commands  # noqa: F401
from mghdata.cli.app import app
from mghdata.errors import MghdataError

__all__ = ["app", "main"]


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
