"""``recover``: salvage every complete chunk of a recording that was killed mid-write, or damaged.

A file without its footer or summary, cut anywhere, or with a chunk that fails its CRC gives a complete,
indexed MCAP of every complete chunk and of the complete messages at the start of a chunk cut short
(:class:`~mghdata.log.reader.FlightLogReader` with ``salvage=True``). A file with no message to salvage is
one :class:`~mghdata.errors.BadInputError` (like ``mcap recover``'s non-zero exit), and no output.
"""

from __future__ import annotations

from pathlib import Path

from mghdata.errors import BadInputError
from mghdata.log.copy import copy_log
from mghdata.log.reader import FlightLogReader
from mghdata.outputs import staged_output


def recover(path: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    """Copy what is readable of ``path`` into a complete, indexed MCAP at ``out``."""
    reader = FlightLogReader(path, salvage=True)
    with staged_output(out, overwrite, inputs=[path]) as staging:
        messages = copy_log(reader, staging)
        if messages == 0 and reader.truncated:
            raise BadInputError(f"nothing to salvage: {reader.problem}", reader.path)
    summary = {"messages": messages, "was_truncated": reader.truncated, "path": str(out)}
    return summary | ({"damage": reader.problem} if reader.problem else {})
