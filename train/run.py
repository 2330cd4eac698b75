"""The run folder every train stage writes (DESIGN.md, "Runs"), so every stage lists, logs and resumes alike.

``RUN/config.yaml`` (the resolved config and its provenance: the git revision and the content hash of
every input), ``metrics.jsonl`` (one JSON row per episode or epoch; other ``*.jsonl`` streams beside it),
``tensorboard/`` (tags grouped ``charts/``, ``losses/``, ``eval/`` as CleanRL does), ``checkpoints/``
(models as safetensors + JSON sidecar, ``trainer.pt`` for ``--resume``) and ``summary.json``, written last.

The folder is claimed by its process (a second writer is refused) and is an :class:`~mghdata.outputs.InPlaceOutput`:
it counts as written from its first trainer checkpoint (or its summary); a run that fails or is stopped before
then leaves no folder behind, and the run it was to replace (``--overwrite``) stays. ``--resume`` writes only to
the folder it is given (:func:`saved_config` points the config there, even in a copy of another run).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import time
from dataclasses import asdict, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import torch
import yaml

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.outputs import InPlaceOutput
from train.checkpoint import TRAINER_FILE, load_trainer, save_trainer

TAG_GROUPS = ("charts/", "losses/", "eval/")
Config = TypeVar("Config")


class Run:
    """One run folder: made fresh (``overwrite`` to replace one) or reopened to ``resume`` from its trainer
    checkpoint; ``provenance`` adds facts (input sizes, a world model's fidelity) to the inputs' hashes, and
    ``inputs`` may not be the folder or lie in it. ``budget`` names the config field that says how long the
    stage trains: a finished run resumes only to a larger one (with the same budget there is nothing to do,
    and its summary stays as it is)."""

    def __init__(self, cfg: Any, *, overwrite: bool = False, resume: bool = False,
                 inputs: dict[str, str | Path | None] | None = None, provenance: dict | None = None,
                 budget: str | None = None) -> None:
        self.path = Path(cfg.output)
        self.resumed = resume
        inputs = inputs or {}
        if resume:
            if not self.trainer_path.exists():
                raise BadInputError("has no checkpoint to resume from (checkpoints/trainer.pt): not a run folder, or "
                                    "one stopped before its first checkpoint; start it again with --overwrite",
                                    self.path)
            self._output = InPlaceOutput(self.path, inputs=inputs.values(), existing=True)
            self.provenance = _saved_provenance(self.path)
        else:
            self._output = InPlaceOutput(self.path, overwrite, inputs=inputs.values(), complete=run_started)
            try:
                (self.path / "checkpoints").mkdir(parents=True)
                facts = {"git_revision": git_revision(),
                         **{f"{name}_hash": input_hash(p) for name, p in inputs.items() if p},
                         **(provenance or {})}
                self.provenance = facts
                (self.path / "config.yaml").write_text(yaml.safe_dump({**config_dict(cfg), "provenance": facts},
                                                                      sort_keys=False))
            except BaseException:
                self._output.close(failed=True)
                raise
        self.cfg = cfg
        self.budget = budget
        self._tensorboard: Any = None  # opened on the first scalar, so a resumed run can hide points first
        self._purge_step: int | None = None
        self._streams: dict[str, Any] = {}
        self.started = time.time()

    @property
    def tensorboard(self) -> Any:
        if self._tensorboard is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tensorboard = SummaryWriter(str(self.path / "tensorboard"), purge_step=self._purge_step)
        return self._tensorboard

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def trainer_path(self) -> Path:
        return self.checkpoints / TRAINER_FILE

    def log(self, row: dict, stream: str = "metrics") -> None:
        """One JSON row of ``STREAM.jsonl`` (appended, flushed: a crash keeps every row written)."""
        if stream not in self._streams:
            self._streams[stream] = (self.path / f"{stream}.jsonl").open("a")
        self._streams[stream].write(json.dumps(row) + "\n")
        self._streams[stream].flush()

    def scalars(self, step: int, values: dict[str, float | None]) -> None:
        """TensorBoard scalars at ``step``; every tag is in one of :data:`TAG_GROUPS`."""
        for tag, value in values.items():
            if not tag.startswith(TAG_GROUPS):
                raise ValueError(f"TensorBoard tag {tag!r} is outside {TAG_GROUPS}")
            if value is not None:
                self.tensorboard.add_scalar(tag, float(value), step)

    def save_trainer(self, state: dict) -> None:
        """The trainer checkpoint ``--resume`` goes on from; the first one makes the run folder one to keep."""
        save_trainer(self.trainer_path, state)
        self._output.commit()

    def load_trainer(self, device: str | torch.device = "cpu") -> dict:
        return load_trainer(self.trainer_path, device)

    def restore(self, state: dict, **parts: Any) -> None:
        """``part.load_state_dict(state[name])`` for every named part (models, optimisers) of a trainer
        checkpoint; one of another configuration (other shapes, other parameter groups) is one line."""
        try:
            for name, part in parts.items():
                part.load_state_dict(state[name])
        except (KeyError, ValueError, RuntimeError) as exc:
            reason = (str(exc).splitlines() or [exc.__class__.__name__])[0][:160]
            raise BadInputError(f"cannot be resumed with this configuration (its checkpoint: {reason})",
                                self.path) from None

    def rewind(self, key: str, last: int, streams: tuple[str, ...] = ("metrics",), step: int | None = None) -> None:
        """Back to the trainer checkpoint a resumed run goes on from: rows of each ``streams`` file whose ``key`` is
        past ``last`` (written by a run stopped before its next checkpoint) and a row cut short are dropped, the
        TensorBoard points from ``step`` on are hidden, ``summary.json`` (the mark of a finished run) goes, and
        ``config.yaml`` records the config it now goes on with (``--steps`` may have raised the budget). Called
        once the checkpoint is loaded, so a refused resume changes nothing; a finished run is refused here (after
        every other refusal) unless its budget was raised."""
        _refuse_finished(self.path, self.cfg, self.budget)
        for stream in streams:
            path, kept = self.path / f"{stream}.jsonl", []
            for line in path.read_text().splitlines() if path.exists() else []:
                try:
                    if json.loads(line)[key] <= last:
                        kept.append(line + "\n")
                except (ValueError, KeyError, TypeError):
                    pass  # a row cut short by the stop
            path.write_text("".join(kept))
        (self.path / "summary.json").unlink(missing_ok=True)
        (self.path / "config.yaml").write_text(yaml.safe_dump({**config_dict(self.cfg), "provenance": self.provenance},
                                                              sort_keys=False))
        if step is not None:
            if self._tensorboard is not None:
                self._tensorboard.close()
                self._tensorboard = None
            # TensorBoard reads event files in name order, a name starting with the second it was made: the new
            # file, which hides the points from ``step`` on, must start in a later second than the old ones.
            newest = max((int(f.name.split(".")[3]) for f in (self.path / "tensorboard").glob("events.out.tfevents.*")
                          if f.name.split(".")[3].isdigit()), default=0)
            while time.time() < newest + 1:
                time.sleep(0.05)
            self._purge_step = step

    def finish(self, summary: dict) -> Path:
        """Write ``summary.json`` (the run's headline figures; its presence marks the run finished) and close."""
        (self.path / "summary.json").write_text(json.dumps(summary, indent=2, default=_plain))
        self.close()
        return self.path

    def close(self, failed: bool = False) -> None:
        """Close the run's files and let go of the folder; ``failed`` (an error or a signal) before the first
        checkpoint removes the folder and brings back the run it replaced."""
        try:
            for stream in self._streams.values():
                stream.close()
            self._streams.clear()
            if self._tensorboard is not None:
                self._tensorboard.close()
                self._tensorboard = None
        finally:
            self._output.close(failed=failed)

    def __enter__(self) -> Run:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.close(failed=exc_type is not None)


def run_started(run: Path) -> bool:
    """Whether a run folder is one to keep: it has its first trainer checkpoint (``--resume`` goes on from it) or
    its summary (a stage that saves no trainer state)."""
    return (run / "checkpoints" / TRAINER_FILE).exists() or (run / "summary.json").exists()


def config_dict(cfg: Any) -> dict:
    """A config dataclass as plain YAML-able values (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def saved_config(cls: type[Config], run: str | Path, **changes: Any) -> Config:
    """The config ``run`` was started with (its ``config.yaml``), with ``changes`` that are not None applied:
    what ``--resume`` continues (``--steps`` may raise the budget). Its ``output`` is ``run`` itself, whatever
    the file says: a copy of a run resumes in the copy, never in the folder it was copied from."""
    path = Path(run) / "config.yaml"
    try:
        saved = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        raise BadInputError("is not a run folder (no readable config.yaml)", run) from None
    if not isinstance(saved, dict):
        raise BadInputError("is not a run folder (config.yaml is not a mapping)", run)
    names = {f.name for f in fields(cls)}
    known = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items() if k in names}
    try:
        cfg = cls(**known)
    except TypeError as exc:
        raise BadInputError(f"config.yaml does not fit this version's settings ({exc})", run) from None
    cfg = replace(cfg, **{k: v for k, v in changes.items() if v is not None})
    return replace(cfg, output=str(run)) if "output" in names else cfg


def _refuse_finished(run: Path, cfg: Any, budget: str | None) -> None:
    """Refuse to resume a finished run (its summary.json, not marked interrupted) to a budget it has reached:
    the resumed session would train nothing and rewrite the summary without the figures of its training."""
    try:
        summary = json.loads((run / "summary.json").read_text())
        saved = yaml.safe_load((run / "config.yaml").read_text())
    except (OSError, ValueError, yaml.YAMLError):
        return  # not finished (or not readably): resume as usual
    if budget is None or not isinstance(summary, dict) or summary.get("interrupted") is True:
        return
    before = saved.get(budget) if isinstance(saved, dict) else None
    if isinstance(before, int | float) and getattr(cfg, budget) <= before:
        raise BadInputError(f"is finished ({budget}: {before}); to train on, resume it with a larger budget "
                            "(--steps), or start again with --overwrite", run)


def torch_device(name: str) -> torch.device:
    """``auto`` (CUDA where present, else the CPU), ``cpu`` or ``cuda``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        raise BadArgumentError(f"--device must be auto, cpu or cuda, got {name!r}")
    if name == "cuda" and not torch.cuda.is_available():
        raise BadArgumentError("--device cuda: no CUDA device on this machine")
    return torch.device(name)


def _saved_provenance(run: Path) -> dict:
    """The ``provenance:`` block of a run's config.yaml (empty where it has none)."""
    try:
        saved = yaml.safe_load((run / "config.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return {}
    facts = saved.get("provenance") if isinstance(saved, dict) else None
    return facts if isinstance(facts, dict) else {}


def _plain(value: object) -> object:
    return asdict(value) if is_dataclass(value) else str(value)


def input_hash(path: str | Path) -> str:
    """Content hash of an input: a dataset or run folder (every file), or one file."""
    path = Path(path)
    if path.is_dir():
        return dataset_hash(path)
    digest = hashlib.sha256(_canonical_bytes(path) if path.exists() else b"")
    return digest.hexdigest()[:16]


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
