"""One root error for everything a user can get wrong.

The CLI turns any :class:`MghdataError` into a single line on stderr and a
non-zero exit; anything else is a bug and keeps its traceback. Code that decodes
a file's bytes wraps the decoding in :func:`damaged_input`, so whatever a library
raises on damaged data becomes one :class:`BadInputError` naming that file.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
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


DAMAGED_DATA: tuple[type[BaseException], ...] = (
    ValueError,  # UnicodeDecodeError, json.JSONDecodeError, pyarrow.ArrowInvalid, numpy casts
    KeyError, IndexError, TypeError,  # a decoded document without the fields, or of the shape, it should have
    EOFError, struct.error, zlib.error, OSError,  # short reads, bad lengths, bad deflate; pyarrow's ArrowIOError
)
"""What parsers raise on damaged bytes; inside :func:`damaged_input` they are the file's fault, not a bug."""


def first_line(exc: BaseException) -> str:
    """An exception as a short phrase for a one-line message: its class and the first line of its text."""
    text = (str(exc).strip().splitlines() or [""])[0][:160]
    return f"{exc.__class__.__name__}: {text}" if text else exc.__class__.__name__


@contextmanager
def damaged_input(path: str | Path, what: str = "damaged or not of the expected kind",
                  also: tuple[type[BaseException], ...] = ()) -> Iterator[None]:
    """Turn what a library raises while decoding ``path`` (:data:`DAMAGED_DATA`, plus ``also``: a library's own
    error classes) into one :class:`BadInputError` naming the file. Keep the block to the decoding: an error
    there means the file is at fault; the same error elsewhere would be a bug and keeps its traceback."""
    try:
        yield
    except MghdataError:
        raise
    except (*DAMAGED_DATA, *also) as exc:
        raise BadInputError(f"{what} ({first_line(exc)})", path) from None
