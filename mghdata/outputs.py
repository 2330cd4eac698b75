"""Output paths: refuse to overwrite unless asked, and never leave half an output behind."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mghdata.errors import OutputExistsError


def check_output(path: str | Path, overwrite: bool) -> Path:
    """Raise unless ``path`` is free or ``overwrite`` is set."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError("exists; pass --overwrite to replace it", path)
    return path


def remove_path(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def staged_output(path: str | Path, overwrite: bool) -> Iterator[Path]:
    """Yield a staging path beside ``path``; move it into place only if the block succeeds.

    A failure (bad input, Ctrl-C) leaves any existing output untouched and no partial one.
    """
    path = check_output(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.with_name(f".{path.name}.partial")
    remove_path(staging)
    try:
        yield staging
    except BaseException:
        remove_path(staging)
        raise
    remove_path(path)
    staging.rename(path)
