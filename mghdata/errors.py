"""One root error for everything a user can get wrong.

The CLI turns any :class:`MghdataError` into a single line on stderr and a
non-zero exit; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class MghdataError(Exception):
    """A user-facing error: the message names the thing and the problem."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class BadInputError(MghdataError):
    """An input file is missing, truncated, corrupt or of the wrong kind."""


class BadArgumentError(MghdataError):
    """A command-line argument or config value is impossible."""


class OutputExistsError(MghdataError):
    """An output path exists and ``--overwrite`` was not given."""


class VehicleError(MghdataError):
    """A vehicle could not be reached or dropped its link."""


class LinkLostError(VehicleError):
    """A vehicle that was answering fell silent (no state or telemetry within its link timeout)."""
