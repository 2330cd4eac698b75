"""Output paths: claimed by one writer, never an input, and never left half-written.

One mechanism for every command that writes:

- :class:`OutputClaim`: the exclusive right to write one path, a lock file beside it (``.NAME.lock``, holding
  the writer's pid) locked with ``flock``. A second writer is refused at once ("being written by another
  process (pid N)"); the kernel drops the lock of a process that dies however it dies, so a stale lock file
  is simply taken over.
- :func:`refuse_inputs`: an output that is, contains or lies inside one of the command's inputs is refused.
- :func:`staged_output`: claim, write to ``.NAME.partial`` beside the output, move it into place only when the
  block succeeds (``--overwrite`` included: the old output stays until the new one is complete); any failure or
  signal (``BaseException``) removes the staging. A recording passes ``salvage``, so an interrupted one keeps
  what it captured.
- :class:`InPlaceOutput`: the same for a run folder, which is written where it will stay (TensorBoard and
  ``--resume`` read it while it grows): it counts as complete from its first checkpoint (``commit``); until
  then a failure removes it, and the run it replaces (``--overwrite``) waits aside and comes back.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from mghdata.errors import BadArgumentError, MghdataError, OutputExistsError

WRITE_FAILURES = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
"""Errors only a write raises (a full disk or quota, a file-size limit, a read-only file system): inside
:func:`staged_output` they are the output's, and said as such in one line."""


_BEING_WRITTEN = "is being written by another process (pid {pid}); wait for it or choose another output"


class OutputWriteError(MghdataError):
    """An output could not be written (a full or read-only disk); nothing of it was left behind."""


def check_output(path: str | Path, overwrite: bool, inputs: Iterable[str | Path | None] = ()) -> Path:
    """Raise unless ``path`` is free or ``overwrite`` is set, and is none of ``inputs`` (:func:`refuse_inputs`).
    A check to fail fast with, before the work: the claim (:func:`claim_output`) is what guarantees."""
    path = Path(path)
    refuse_inputs(path, inputs)
    if (path.exists() or path.is_symlink()) and not overwrite:
        writer = OutputClaim.holder(path)
        if writer is not None:
            raise OutputExistsError(_BEING_WRITTEN.format(pid=writer), path)
        _refuse_existing(path, overwrite)
    return path


def _refuse_existing(path: Path, overwrite: bool) -> None:
    """The check made again once ``path`` is claimed (by this process: no other writer to name)."""
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise OutputExistsError("exists; pass --overwrite to replace it", path)


def refuse_inputs(output: str | Path, inputs: Iterable[str | Path | None]) -> None:
    """Refuse an ``output`` that is one of ``inputs``, contains one or lies inside one (symlinks followed):
    writing it would replace or change the command's own input."""
    out = Path(output).resolve()
    for given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        if out == source or (out.exists() and source.exists() and os.path.samefile(out, source)):
            raise BadArgumentError(f"is also the input {given}; write the output to another path", output)
        if source in out.parents:
            raise BadArgumentError(f"lies inside the input {given}; write the output outside it", output)
        if out in source.parents:
            raise BadArgumentError(f"contains the input {given}; write the output to another path", output)


def remove_path(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def staging_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.partial")


def _aside_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.replaced")


class OutputClaim:
    """The exclusive right to write ``path`` while held (a context manager; :meth:`release` lets go).

    The lock file ``.NAME.lock`` beside ``path`` is ``flock``-ed: the lock lives as long as the open file, so it
    cannot outlive its process. Released, the lock file is removed while still locked; a writer that opened it
    just before then finds, once it holds the lock, that the file it locked is no longer the one at that name,
    and tries again.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._fd: int | None = None
        self._acquire()

    def _acquire(self) -> None:
        while True:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:  # a read-only or full disk, a folder without write permission, a file as folder
                where = f"{exc.filename}: " if exc.filename and Path(exc.filename) != self.lock_path else ""
                raise OutputWriteError(f"cannot be written ({where}{exc.strerror or exc})", self.path) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = os.read(fd, 32).decode(errors="replace").strip()
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise OutputExistsError(_BEING_WRITTEN.format(pid=holder or "unknown"), self.path) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # released and removed meanwhile: claim the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    @staticmethod
    def holder(path: str | Path) -> str | None:
        """The pid of the process writing ``path`` now, if one is (``"unknown"`` if it has not said yet)."""
        path = Path(path)
        try:
            fd = os.open(path.with_name(f".{path.name}.lock"), os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return os.read(fd, 32).decode(errors="replace").strip() or "unknown"
        finally:
            os.close(fd)
        return None

    def release(self) -> None:
        if self._fd is not None:
            self.lock_path.unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> OutputClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim_output(path: str | Path, overwrite: bool, inputs: Iterable[str | Path | None] = ()) -> OutputClaim:
    """Claim ``path`` for writing after the checks every output gets: not an input, free unless ``overwrite``
    (checked again under the claim: another writer may have finished meanwhile)."""
    path = check_output(path, overwrite, inputs)
    claim = OutputClaim(path)
    try:
        _refuse_existing(path, overwrite)
    except BaseException:
        claim.release()
        raise
    return claim


def _move_into_place(staging: Path, path: Path) -> None:
    """``staging`` becomes ``path`` in one rename (a file's bytes on disk first, so a crash cannot leave the name
    on an empty file); a folder it replaces waits aside until the rename is done."""
    if staging.is_file():
        with open(staging, "rb") as f:
            os.fsync(f.fileno())
    if not (path.is_dir() and not path.is_symlink()):
        os.replace(staging, path)
        return
    aside = _aside_path(path)
    remove_path(aside)
    path.rename(aside)
    try:
        staging.rename(path)
    except BaseException:
        aside.rename(path)
        raise
    remove_path(aside)


@contextmanager
def staged_output(path: str | Path, overwrite: bool, inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """Yield a staging path beside ``path`` (free: write a file or make a folder there); it is moved into place
    only if the block succeeds.

    ``path`` is claimed for the whole block (:func:`claim_output`). A failure or signal (bad input, full disk,
    Ctrl-C, SIGTERM) removes the staging and leaves any existing output untouched; a full or read-only disk is
    said in one line (:class:`OutputWriteError`).
    """
    path = Path(path)
    with claim_output(path, overwrite, inputs):
        staging = staging_path(path)
        remove_path(staging)  # a killed writer's leftover: the claim says no live one owns it
        replacing = path.exists()
        try:
            yield staging
        except BaseException as exc:
            remove_path(staging)
            _raise_write_failure(exc, path, "nothing was written" + (
                "; the output it was to replace is unchanged" if replacing else ""))
            raise
        try:
            _move_into_place(staging, path)
        finally:
            remove_path(staging)


def _raise_write_failure(exc: BaseException, path: Path, outcome: str) -> None:
    """Raise a write-only ``OSError`` (:data:`WRITE_FAILURES`) as the output's one-line error; others go on."""
    if isinstance(exc, OSError) and _errno(exc) in WRITE_FAILURES:
        raise OutputWriteError(f"cannot be written ({os.strerror(_errno(exc) or 0)}): {outcome}", path) from exc


def _errno(exc: OSError) -> int | None:
    """An OSError's errno; pyarrow's carry it only in their text (``[errno 28]``)."""
    if exc.errno is not None:
        return exc.errno
    found = re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
    return int(found.group(1)) if found else None


class InPlaceOutput:
    """An output written where it stays, claimed, and all-or-nothing until it is *complete*.

    For outputs read while they grow, whose every part counts the moment it is written: a run folder
    (TensorBoard, ``--resume``) and a recording (what a ``kill -9`` leaves must be where the user looks, for
    ``mghdata dataset recover``). ``complete(path)`` says whether what is at ``path`` is worth keeping: a run
    from its first trainer checkpoint, a recording from its first message.

    Opened, it claims ``path`` and moves an output already there (``overwrite``) aside (``.NAME.replaced``).
    :meth:`commit` (or ``complete`` at :meth:`close`) keeps the new output and removes the old one; a failure
    before then removes the new output and puts the old one back. A writer killed before its commit leaves the
    old one aside: the next claim keeps the new one if it is complete, else the old one. ``existing=True``
    reopens an output that is complete already (``--resume``): only the claim.
    """

    def __init__(self, path: str | Path, overwrite: bool = False, inputs: Iterable[str | Path | None] = (),
                 complete: Callable[[Path], bool] | None = None, existing: bool = False) -> None:
        self.path = Path(path)
        self._complete = complete or (lambda _: False)
        self._claim: OutputClaim | None
        if existing:
            refuse_inputs(self.path, inputs)
            self._claim = OutputClaim(self.path)
        else:
            self._claim = claim_output(self.path, overwrite, inputs)
        self.committed = existing
        self._aside: Path | None = None
        if existing:
            return
        try:
            leftover = _aside_path(self.path)
            if leftover.exists() or leftover.is_symlink():  # a writer killed before its commit
                if self.path.exists() and self._complete(self.path):
                    remove_path(leftover)
                else:
                    remove_path(self.path)
                    leftover.rename(self.path)
                _refuse_existing(self.path, overwrite)
            if self.path.exists() or self.path.is_symlink():
                self._aside = _aside_path(self.path)
                self.path.rename(self._aside)
        except BaseException:
            self._claim.release()
            raise

    def commit(self) -> None:
        """The new output is complete enough to keep: the one it replaced goes."""
        if not self.committed:
            self.committed = True
            if self._aside is not None:
                remove_path(self._aside)
                self._aside = None

    def close(self, failed: bool = False) -> None:
        """Let go of the claim. ``failed`` before the output is complete: remove it, bring back the old one."""
        if self._claim is None:
            return
        try:
            if not self.committed:
                if failed and not (self.path.exists() and self._complete(self.path)):
                    remove_path(self.path)
                    if self._aside is not None:
                        self._aside.rename(self.path)
                        self._aside = None
                else:
                    self.commit()
        finally:
            self._claim.release()
            self._claim = None


@contextmanager
def output_in_place(path: str | Path, overwrite: bool, inputs: Iterable[str | Path | None] = (),
                    complete: Callable[[Path], bool] | None = None) -> Iterator[Path]:
    """:class:`InPlaceOutput` as a block: yields ``path`` to write at; a failure or signal in the block keeps the
    output only if it is ``complete`` (else removes it and brings back the one it was to replace)."""
    output = InPlaceOutput(path, overwrite, inputs, complete)
    try:
        yield output.path
    except BaseException as exc:
        output.close(failed=True)
        _raise_write_failure(exc, output.path, "what was written until then is kept there, cut short"
                             if output.committed else "nothing was written")
        raise
    output.close()
