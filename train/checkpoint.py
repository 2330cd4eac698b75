"""One checkpoint format for every stage: weights as safetensors, everything else in a JSON sidecar beside them.

A saved model (a policy, a world model) is ``NAME.safetensors`` + ``NAME.json``; the sidecar
says what the weights are (``kind``, the architecture, normalisers, provenance), so a file is
loaded without trusting code or pickles. Resuming a run needs the optimisers and counters too:
``trainer.pt``, read with ``weights_only=True`` (tensors and plain containers only).
Every damaged, missing or foreign file is one :class:`~mghdata.errors.BadInputError` naming it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from mghdata.errors import BadInputError

TRAINER_FILE = "trainer.pt"


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [exc.__class__.__name__])[0][:160]


def _refusal(exc: BaseException) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in a phrase: its long explanation of the
    ``weights_only`` default comes first, the fact (the Python object the file asked for) later."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if lines and lines[0].startswith("Weights only load failed"):
        fact = next((line for line in lines[1:] if "GLOBAL" in line or "Unsupported" in line), "")
        return f"it asks for Python objects, not only tensors: {fact[:140]}" if fact else "it asks for Python objects"
    return _first_line(exc)


def save_weights(path: str | Path, tensors: dict[str, torch.Tensor], sidecar: dict) -> Path:
    """``tensors`` to ``path`` (.safetensors) and ``sidecar`` to the .json beside it."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(path))
    path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2))
    return path


def load_sidecar(path: str | Path, what: str, kinds: tuple[str, ...] | None = None,
                 format_version: int | None = None) -> dict:
    """The JSON sidecar of the checkpoint ``path``, checked: it exists, parses, is of one of ``kinds`` (when
    given; a sidecar without ``kind`` counts as the first) and of ``format_version`` (when given)."""
    sidecar = Path(path).with_suffix(".json")
    if not Path(path).exists() or not sidecar.exists():
        raise BadInputError(f"no {what} checkpoint (expected {Path(path).name} and its .json sidecar)", path)
    try:
        meta = json.loads(sidecar.read_text())
        if not isinstance(meta, dict):
            raise ValueError("not a mapping")
    except (OSError, UnicodeDecodeError, ValueError):
        raise BadInputError(f"sidecar is damaged or not an mghdata {what}", sidecar) from None
    if kinds is not None and meta.get("kind", kinds[0]) not in kinds:
        raise BadInputError(f"is a {meta.get('kind')!r} checkpoint, not an mghdata {what}", sidecar)
    if format_version is not None and meta.get("format_version") != format_version:
        raise BadInputError(f"is a {what} of format {meta.get('format_version')}; this version reads format "
                            f"{format_version} (retrain it)", sidecar)
    return meta


def load_weights(path: str | Path, what: str, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """The tensors of ``path``; a damaged file is one line."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(path), device=str(device))
    except (SafetensorError, RuntimeError, OSError) as exc:
        raise BadInputError(f"cannot load {what} weights ({_first_line(exc)})", path) from None


def load_state(module: torch.nn.Module, tensors: dict[str, torch.Tensor], path: str | Path, what: str) -> None:
    """``module.load_state_dict(tensors)``; weights of another architecture are one line naming ``path``."""
    try:
        module.load_state_dict(tensors)
    except (RuntimeError, KeyError) as exc:
        raise BadInputError(f"{what} weights do not fit its sidecar's architecture ({_first_line(exc)})",
                            path) from None


def save_trainer(path: str | Path, state: dict) -> None:
    """Optimiser states, counters and random-generator states for ``--resume`` (written atomically, so a run
    stopped mid-save resumes from the previous one)."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    torch.save(state, partial)
    partial.replace(path)


def load_trainer(path: str | Path, device: str | torch.device = "cpu") -> dict:
    """What :func:`save_trainer` wrote; damaged or hostile files (anything but tensors and plain containers) are
    refused in one line."""
    path = Path(path)
    if not path.exists():
        raise BadInputError("has no checkpoint to resume from", path.parent.parent)
    try:
        state = torch.load(path, weights_only=True, map_location=device)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file; all mean "cannot resume"
        raise BadInputError(f"cannot be resumed: its trainer checkpoint is damaged or unsafe ({_refusal(exc)})",
                            path) from None
    if not isinstance(state, dict):
        raise BadInputError("cannot be resumed: its trainer checkpoint is not a mapping", path)
    return state
