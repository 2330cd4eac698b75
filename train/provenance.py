"""Provenance of a run: the content hash of its inputs and the git revision of the code."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path


def dataset_hash(root: str | Path) -> str:
    """Content hash of a dataset's files (provenance of every run).

    JSON files are hashed as their sorted-key form: lerobot writes ``meta/stats.json``
    with its keys in set order, which changes with Python's per-process hash seed,
    so the same data written twice would otherwise hash differently.
    """
    digest = hashlib.sha256()
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode())
            digest.update(_canonical_bytes(path))
    return digest.hexdigest()[:16]


def _canonical_bytes(path: Path) -> bytes:
    if path.suffix == ".json":
        try:
            return json.dumps(json.loads(path.read_text()), sort_keys=True).encode()
        except (UnicodeDecodeError, json.JSONDecodeError):
            pass  # not valid JSON: its bytes are its content
    return path.read_bytes()


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except OSError:
        return "unknown"
