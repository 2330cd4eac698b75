"""One progress bar for every training stage (rich), so long runs look the same."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

COLUMNS = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())


@contextmanager
def episode_progress(total: int, label: str, enabled: bool = True) -> Iterator[Callable[[int], None]]:
    """A bar over ``total`` units; yields ``advance(n=1)``."""
    with Progress(*COLUMNS, disable=not enabled) as bar:
        task = bar.add_task(label, total=total)
        yield lambda n=1: bar.advance(task, n)
