"""The ``mghdata`` command: thin sub-commands over library functions, one module per group.

:mod:`~mghdata.cli.record` (record, target), :mod:`~mghdata.cli.dataset` (info, convert, dataset ...),
:mod:`~mghdata.cli.train` (train ..., options derived from the stages' configs by :mod:`~mghdata.cli.options`),
:mod:`~mghdata.cli.eval` (eval ..., demo) and :mod:`~mghdata.cli.sim` (sim, emulate). The only part of
``mghdata`` that imports ``train`` and ``eval``.

:func:`main` is the one error boundary of every command: a mistyped or incomplete command line prints the
usage line and one error line (exit 2); user errors (:class:`~mghdata.errors.MghdataError`) and failed file
operations (a read-only or full disk, a permission) print one line naming the file (exit 1); Ctrl-C and
SIGTERM exit 130 after the command has closed its files and removed its staged outputs; bugs keep their
traceback and say that they are bugs.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback

import typer
from typer._click.exceptions import NoArgsIsHelpError, UsageError  # typer vendors click: not the `click` package's
from typer.core import TyperGroup

from mghdata.cli import dataset, foxglove, record, sim  # noqa: F401  (each registers its commands; train on demand)
from mghdata.cli import eval as eval_commands  # noqa: F401
from mghdata.cli.app import app
from mghdata.errors import MghdataError

__all__ = ["app", "main"]

BUG_REPORT = ("this is a bug in mghdata, not a problem with your input: please report it with the command you "
              "ran and the traceback above")


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM as Ctrl-C: the command unwinds the same way (files closed, staging removed, exit 130)."""
    raise KeyboardInterrupt


def _os_error(exc: OSError) -> str:
    """``<file>: <problem>`` for a failed file operation (ENOSPC, EROFS, EACCES ...)."""
    problem = exc.strerror or str(exc)
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    return f"{' -> '.join(names)}: {problem}" if names else problem


def _context_of(args: list[str]) -> typer.Context:
    """A bare context of the command ``args`` name, for its usage line: click's parser raises some usage errors
    (an option without its value) without one."""
    ctx = typer.Context(typer.main.get_command(app), info_name="mghdata")
    for name in args:
        sub = ctx.command.get_command(ctx, name) if isinstance(ctx.command, TyperGroup) else None
        if sub is None:
            break
        ctx = typer.Context(sub, info_name=name, parent=ctx)
    return ctx


def _usage_error(exc: UsageError) -> int:
    """click's usage line and one error line; a group called without a command shows its help."""
    if isinstance(exc, NoArgsIsHelpError):
        if exc.format_message().strip():  # typer has printed the rich help already; plain click has not
            typer.echo(exc.format_message(), err=True)
        return exc.exit_code
    ctx = exc.ctx or _context_of(sys.argv[1:])
    typer.echo(ctx.get_usage(), err=True)
    typer.echo(f"error: {exc.format_message()} (see '{ctx.command_path} --help')", err=True)
    return exc.exit_code


def run() -> int:
    """The command line's exit status, every failure reported on stderr as :func:`main`'s docstring says."""
    try:
        code = app(standalone_mode=False, prog_name="mghdata")
    except MghdataError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 1
    except UsageError as exc:
        return _usage_error(exc)
    except (KeyboardInterrupt, typer.Abort):
        typer.echo("interrupted", err=True)
        return 130
    except typer.Exit as exc:
        return exc.exit_code
    except OSError as exc:  # the last catch: code that opened the file did not name the problem itself
        typer.echo(f"error: {_os_error(exc)}", err=True)
        return 1
    except Exception:  # noqa: BLE001 - a bug: its traceback, then what to do about it
        traceback.print_exc()
        typer.echo(f"error: {BUG_REPORT}", err=True)
        return 1  # returning (not exiting here) frees the traceback's frames while the interpreter is whole
    return code if isinstance(code, int) else 0


def main() -> None:
    """Entry point: see the module docstring for what each kind of failure prints and exits with."""
    # lerobot's dataset edits print tqdm bars per file; our commands show their own.
    os.environ.setdefault("TQDM_DISABLE", "1")
    import cv2

    cv2.setNumThreads(1)  # OpenCV's thread pool only costs on the small images the simulator renders
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # called outside the main thread (an embedding program): its signals stay its own
        previous = None
    try:
        code = run()
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    sys.exit(code)


if __name__ == "__main__":
    main()
