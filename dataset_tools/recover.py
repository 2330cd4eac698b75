"""``recover``: salvage every complete chunk of a recording that was killed mid-write."""

from __future__ import annotations

from pathlib import Path

from mghdata.log.copy import copy_log
from mghdata.log.reader import FlightLogReader
from mghdata.outputs import staged_output


def recover(path: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    """Copy what is readable of ``path`` into a complete, indexed MCAP at ``out``."""
    reader = FlightLogReader(path, salvage=True)
    with staged_output(out, overwrite) as staging:
        messages = copy_log(reader, staging)
    return {"messages": messages, "was_truncated": reader.truncated, "path": str(out)}
