"""Provenance of a run: the content hash of its inputs and the git revision of the code."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path


def dataset_hash(root: str | Path) -> str:
    """Content hash of a dataset's files (provenance of every run)."""
    digest = hashlib.sha256()
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except OSError:
        return "unknown"
