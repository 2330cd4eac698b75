"""Writes that cannot lose data: one writer per output, staged outputs moved into place only when complete
(``--overwrite`` included), failures and signals clean up, ``--resume`` writes only to ``-o``, no command
replaces its own input, and a full disk leaves no half output that looks valid."""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from mghdata.cli import main
from mghdata.errors import BadArgumentError, BadInputError, LinkLostError, OutputExistsError, VehicleError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_EPISODE
from mghdata.outputs import OutputClaim, OutputWriteError, check_output, output_in_place, refuse_inputs, staged_output


def run(capsys: pytest.CaptureFixture, *args: str | Path) -> tuple[int, str, str]:
    sys.argv = ["mghdata", *map(str, args)]
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def one_line_error(code: int, err: str, *words: str) -> str:
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def digest(path: Path) -> dict[str, str]:
    """Every file under ``path`` (or ``path`` itself) by its content hash: equal digests, unchanged bytes."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return {str(p.relative_to(path.parent)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def leftovers(folder: Path) -> list[str]:
    """Claims, staging and outputs set aside that a writer left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if p.name.endswith((".lock", ".partial", ".replaced")))


def cli(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "mghdata.cli", *map(str, args)]


def ctrl_c_works() -> None:
    """A child's SIGINT is Python's KeyboardInterrupt even where the runner was started with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(path: Path, proc: subprocess.Popen, min_bytes: int = 1, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and (path.is_dir() or path.stat().st_size >= min_bytes):
            return
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.02)
    raise AssertionError(f"{path} never appeared")


# --- the mechanism -------------------------------------------------------------------------------------------

def test_a_second_writer_is_refused_while_the_first_holds_the_output(tmp_path: Path) -> None:
    out = tmp_path / "out.bin"
    with staged_output(out, overwrite=False) as staging:
        staging.write_bytes(b"first")
        for overwrite in (False, True):
            with pytest.raises(OutputExistsError, match=rf"being written by another process \(pid {os.getpid()}\)"):
                with staged_output(out, overwrite=overwrite):
                    pass
    assert out.read_bytes() == b"first" and leftovers(tmp_path) == []


def test_an_output_being_written_in_place_names_its_writer(tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"a recording, growing")
    with OutputClaim(out):
        with pytest.raises(OutputExistsError, match=rf"being written by another process \(pid {os.getpid()}\)"):
            check_output(out, overwrite=False)
    with pytest.raises(OutputExistsError, match="exists; pass --overwrite"):
        check_output(out, overwrite=False)


def test_a_killed_writers_claim_and_staging_are_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "out.bin"
    (tmp_path / ".out.bin.lock").write_text("999999999\n")  # no process holds its lock: a writer died
    (tmp_path / ".out.bin.partial").write_bytes(b"half")
    with staged_output(out, overwrite=False) as staging:
        staging.write_bytes(b"whole")
    assert out.read_bytes() == b"whole" and leftovers(tmp_path) == []


@pytest.mark.parametrize("failure", [RuntimeError, KeyboardInterrupt])
@pytest.mark.parametrize("kind", ["file", "folder"])
def test_a_failed_overwrite_keeps_the_old_output_byte_for_byte(tmp_path: Path, kind: str, failure: type) -> None:
    out = tmp_path / "out"
    if kind == "file":
        out.write_bytes(b"old output")
    else:
        (out / "meta").mkdir(parents=True)
        (out / "meta" / "info.json").write_text('{"old": true}')
    before = digest(out)
    with pytest.raises(failure):
        with staged_output(out, overwrite=True) as staging:
            if kind == "file":
                staging.write_bytes(b"new output, half")
            else:
                (staging / "meta").mkdir(parents=True)
                (staging / "meta" / "info.json").write_text('{"new": tr')
            raise failure
    assert digest(out) == before and leftovers(tmp_path) == []
    with staged_output(out, overwrite=True) as staging:  # and a successful one replaces it whole
        staging.write_bytes(b"new output")
    assert out.read_bytes() == b"new output" and leftovers(tmp_path) == []


def test_a_full_disk_inside_a_staged_output_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out.bin"
    out.write_bytes(b"old")
    with pytest.raises(OutputWriteError, match="No space left on device.*nothing was written.*unchanged"):
        with staged_output(out, overwrite=True) as staging:
            staging.write_bytes(b"partial")
            raise OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")  # pyarrow's
    assert out.read_bytes() == b"old" and leftovers(tmp_path) == []


def test_an_output_that_is_in_or_holds_an_input_is_refused(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "meta").mkdir(parents=True)
    (tmp_path / "link").symlink_to(data)
    for out, words in [(data, "is also the input"), (tmp_path / "link", "is also the input"),
                       (data / "meta" / "x.mcap", "lies inside the input"), (tmp_path, "contains the input"),
                       (tmp_path / "link" / "sub", "lies inside the input")]:
        with pytest.raises(BadArgumentError, match=words):
            refuse_inputs(out, [tmp_path / "other", data])
    refuse_inputs(tmp_path / "data-2", [data])  # a sibling with a common prefix is fine


def test_an_in_place_output_is_kept_once_complete_and_else_gives_back_the_old_one(tmp_path: Path) -> None:
    out = tmp_path / "out.log"
    out.write_bytes(b"old")

    def complete(path: Path) -> bool:
        return path.read_bytes().startswith(b"data")

    with pytest.raises(KeyboardInterrupt):
        with output_in_place(out, overwrite=True, complete=complete) as path:
            path.write_bytes(b"")  # nothing captured yet
            raise KeyboardInterrupt
    assert out.read_bytes() == b"old" and leftovers(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        with output_in_place(out, overwrite=True, complete=complete) as path:
            path.write_bytes(b"data, cut short")
            raise KeyboardInterrupt
    assert out.read_bytes() == b"data, cut short" and leftovers(tmp_path) == []


# --- record --------------------------------------------------------------------------------------------------

def test_two_record_processes_to_one_output_cannot_both_succeed(tmp_path: Path) -> None:
    out = tmp_path / "same.mcap"
    procs = [subprocess.Popen(cli("record", "--samples", "150", "--seed", str(seed), "--camera-size", "64x48",
                                  "-o", out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for seed in (1, 2)]
    results = [(p.wait(timeout=120), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 1], results
    loser = next(err for code, err in results if code == 1)
    line = one_line_error(1, loser, str(out))
    assert "being written by another process" in line or "exists" in line
    messages = list(FlightLogReader(out).messages())  # the winner's log, whole: it reads back to the end
    assert messages and sum(m.topic == TOPIC_ACTION for m in messages) >= 150
    assert leftovers(tmp_path) == []


def test_sigterm_to_record_leaves_a_readable_mcap_of_what_it_captured(tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    proc = subprocess.Popen(cli("record", "--samples", "1000000", "--seed", "3", "--camera-size", "64x48", "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(out, proc, min_bytes=20_000)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    actions = sum(1 for m in FlightLogReader(out).messages([TOPIC_ACTION]))  # finished: summary, index, every record
    assert actions > 0 and f"{actions} samples" in err
    assert leftovers(tmp_path) == []


def _fake_recorder(messages: int, error: Exception):
    """``mghdata.recorder.record`` that writes ``messages`` messages, closes the log and raises ``error``."""
    from mghdata.log.writer import FlightLogWriter

    def record(vehicle: object, pilot: object, path: Path, budget: object, **kwargs: object) -> None:
        with FlightLogWriter(path, {"source": "test"}) as log:
            for i in range(messages):
                log.write_json(TOPIC_EPISODE, 1_000 + i, {"episode": 0, "event": "start"})
        raise error

    return record


def test_a_record_that_fails_before_capturing_anything_leaves_nothing(capsys: pytest.CaptureFixture,
                                                                      tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "flight.mcap"
    monkeypatch.setattr("mghdata.recorder.record", _fake_recorder(0, VehicleError("the link would not open")))
    one_line_error(*run(capsys, "record", "--samples", "5", "-o", out)[::2], "the link would not open")
    assert not out.exists() and leftovers(tmp_path) == []  # so the rerun needs no --overwrite
    out.write_bytes(b"an earlier flight")
    one_line_error(*run(capsys, "record", "--samples", "5", "-o", out, "--overwrite")[::2])
    assert out.read_bytes() == b"an earlier flight" and leftovers(tmp_path) == []


def test_a_record_that_loses_its_link_keeps_what_it_captured(capsys: pytest.CaptureFixture, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"an earlier flight")
    monkeypatch.setattr("mghdata.recorder.record", _fake_recorder(3, LinkLostError("no telemetry for 2 s")))
    one_line_error(*run(capsys, "record", "--samples", "5", "-o", out, "--overwrite")[::2], "no telemetry")
    assert len(list(FlightLogReader(out).messages())) == 3 and leftovers(tmp_path) == []


# --- convert -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_convert_leaves_no_partial_and_the_old_output(tmp_path: Path, sim_log: Path,
                                                                     sig: int) -> None:
    out = tmp_path / "ds"
    (out / "meta").mkdir(parents=True)
    (out / "meta" / "info.json").write_text('{"an": "older dataset"}')
    before = digest(out)
    proc = subprocess.Popen(cli("convert", sim_log, "--to", "lerobot", "-o", out, "--overwrite"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_works)
    wait_for(tmp_path / ".ds.partial" / "meta", proc)  # the staging is being written
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert digest(out) == before and leftovers(tmp_path) == []


# --- output = input ------------------------------------------------------------------------------------------

@pytest.fixture
def inputs(tmp_path: Path, sim_log: Path, quad_dataset: Path) -> tuple[Path, Path]:
    """Copies of the session's log and dataset, so a refusal that failed could harm only these."""
    (tmp_path / "in").mkdir()
    log = tmp_path / "in" / "room.mcap"
    shutil.copy(sim_log, log)
    ds = tmp_path / "ds"
    shutil.copytree(quad_dataset, ds)
    return log, ds


REFUSED = {
    "recover onto itself": ["dataset", "recover", "{log}", "-o", "{log}", "--overwrite"],
    "relabel a log onto itself": ["dataset", "relabel", "{log}", "-o", "{log}", "--overwrite"],
    "relabel a dataset onto itself": ["dataset", "relabel", "{ds}", "-o", "{ds}", "--overwrite"],
    "subsample onto itself": ["dataset", "subsample", "{ds}", "--samples", "40", "-o", "{ds}", "--overwrite"],
    "merge onto an input": ["dataset", "merge", "{ds}", "{ds}", "-o", "{ds}", "--overwrite"],
    "split into itself": ["dataset", "split", "{ds}", "-o", "{ds}/split"],
    "convert into the dataset": ["convert", "{ds}", "--to", "mcap", "-o", "{ds}/back.mcap"],
    "convert over the log's folder": ["convert", "{log}", "--to", "lerobot", "-o", "{log.parent}", "--overwrite"],
    "train onto its dataset": ["train", "gan", "--dataset", "{ds}", "--steps", "1", "-o", "{ds}", "--overwrite"],
}


@pytest.mark.parametrize("case", REFUSED)
def test_no_command_replaces_its_own_input(capsys: pytest.CaptureFixture, inputs: tuple[Path, Path],
                                           case: str) -> None:
    log, ds = inputs
    before = digest(log) | digest(ds)
    code, _, err = run(capsys, *(arg.format(log=log, ds=ds) for arg in REFUSED[case]))
    one_line_error(code, err, "the input")
    assert digest(log) | digest(ds) == before
    assert sorted(p.name for p in log.parent.iterdir()) == ["room.mcap"] and leftovers(ds.parent) == []


# --- run folders ---------------------------------------------------------------------------------------------

@dataclass
class TinyConfig:
    output: str
    steps: int = 2


def test_a_run_stopped_before_its_first_checkpoint_leaves_no_folder(tmp_path: Path) -> None:
    from train.run import Run

    cfg = TinyConfig(str(tmp_path / "run"))
    with pytest.raises(KeyboardInterrupt):  # SIGTERM is a KeyboardInterrupt too (the CLI's boundary)
        with Run(cfg) as run:
            run.log({"step": 1})
            raise KeyboardInterrupt
    assert not (tmp_path / "run").exists() and leftovers(tmp_path) == []


def test_a_failed_overwrite_of_a_run_keeps_the_old_run(tmp_path: Path) -> None:
    from train.run import Run

    cfg = TinyConfig(str(tmp_path / "run"))
    with Run(cfg, budget="steps") as run:
        run.save_trainer({"steps": 2})
        run.finish({"steps": 2, "final_return": 1.5})
    before = digest(tmp_path / "run")
    with pytest.raises(ValueError):
        with Run(cfg, overwrite=True) as run:
            run.log({"step": 1})
            raise ValueError("a bad setting found late")
    assert digest(tmp_path / "run") == before and leftovers(tmp_path) == []
    with pytest.raises(RuntimeError):  # past its first checkpoint a run is kept (it can be resumed)
        with Run(cfg, overwrite=True) as run:
            run.save_trainer({"steps": 1})
            raise RuntimeError
    assert (tmp_path / "run" / "checkpoints" / "trainer.pt").exists()
    assert not (tmp_path / "run" / "summary.json").exists() and leftovers(tmp_path) == []


def test_a_run_being_trained_is_refused_to_a_second_trainer(tmp_path: Path) -> None:
    from train.run import Run

    cfg = TinyConfig(str(tmp_path / "run"))
    with Run(cfg) as run:
        run.save_trainer({"steps": 1})
        with pytest.raises(OutputExistsError, match="being written by another process"):
            Run(cfg, resume=True)
        with pytest.raises(OutputExistsError, match="being written by another process"):
            Run(cfg, overwrite=True)


@pytest.fixture
def a2c_run(tmp_path: Path) -> Path:
    from train import a2c
    from train.discrete import RLConfig

    return a2c.train(RLConfig(algo="a2c", output=str(tmp_path / "A"), env="CartPole-v1", episodes=6, checkpoints=1,
                              hidden=(8,), seed=0), progress=False)


def test_resume_of_a_copy_writes_only_to_the_copy(capsys: pytest.CaptureFixture, a2c_run: Path,
                                                  tmp_path: Path) -> None:
    copy = tmp_path / "B"
    shutil.copytree(a2c_run, copy)
    before = digest(a2c_run)
    code, _, err = run(capsys, "train", "a2c", "-o", copy, "--resume", "--episodes", "12")
    assert code == 0, err
    assert digest(a2c_run) == before  # run A is untouched
    assert json.loads((copy / "summary.json").read_text())["episodes"] == 12
    assert len((copy / "metrics.jsonl").read_text().splitlines()) == 12
    import yaml

    assert yaml.safe_load((copy / "config.yaml").read_text())["output"] == str(copy)


def test_resuming_a_finished_run_to_its_own_budget_says_so_and_keeps_its_summary(
        capsys: pytest.CaptureFixture, a2c_run: Path) -> None:
    before = digest(a2c_run)
    code, _, err = run(capsys, "train", "a2c", "-o", a2c_run, "--resume")
    one_line_error(code, err, "is finished", "--steps")
    assert digest(a2c_run) == before


def test_resuming_a_run_without_a_checkpoint_is_one_line(capsys: pytest.CaptureFixture, a2c_run: Path) -> None:
    (a2c_run / "checkpoints" / "trainer.pt").unlink()
    (a2c_run / "summary.json").unlink()
    one_line_error(*run(capsys, "train", "a2c", "-o", a2c_run, "--resume")[::2], "no checkpoint to resume from")
    with pytest.raises(BadInputError, match="no checkpoint"):
        from train.run import Run

        Run(TinyConfig(str(a2c_run.parent / "nothing-here")), resume=True)
    assert not (a2c_run.parent / "nothing-here").exists()


# --- a full disk ---------------------------------------------------------------------------------------------

def _small_tmpfs(tmp_path: Path, script: str) -> str:
    """Run ``script`` (sh) with ``$D`` a 200 KiB tmpfs in a mount namespace of its own; its stdout."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to mount a small tmpfs in")
    disk = tmp_path / "disk"
    disk.mkdir()
    proc = subprocess.run(["unshare", "-m", "sh", "-c", f'mount -t tmpfs -o size=200k tmpfs "$D" || exit 99\n{script}'],
                          capture_output=True, text=True, timeout=180, env={**os.environ, "D": str(disk)})
    if proc.returncode == 99 or "unshare failed" in proc.stderr:
        pytest.skip(f"cannot mount a tmpfs here (needs root or user namespaces): {proc.stderr.strip()[:200]}")
    return proc.stdout


def test_a_full_disk_during_convert_leaves_no_half_dataset(tmp_path: Path, sim_log: Path) -> None:
    command = " ".join(cli("convert", sim_log, "--to", "lerobot", "--image-size", "32", "-o", "$D/ds"))
    out = _small_tmpfs(tmp_path, f'{command} >/dev/null 2>"$D/../err"; echo "rc=$?"; ls -A "$D"')
    err = (tmp_path / "err").read_text()
    assert out.splitlines() == ["rc=1"], out  # nothing at all on the disk: no dataset, no staging, no claim
    one_line_error(1, err, "ds", "No space left on device", "nothing was written")


def test_a_full_disk_during_record_leaves_nothing_that_looks_valid(tmp_path: Path) -> None:
    """A file-size limit (EFBIG) fills the "disk" mid-recording: what the log holds stays, visibly cut short
    (readers refuse it, ``dataset recover`` salvages it); nothing else is left behind."""
    from dataset_tools.recover import recover

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_500_000, 2_500_000))  # a few of the log's 1 MB chunks
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing

    out = tmp_path / "flight.mcap"
    proc = subprocess.run(cli("record", "--samples", "600", "--camera-size", "64x48", "-o", out),
                          capture_output=True, text=True, timeout=120, preexec_fn=small_disk)
    one_line_error(proc.returncode, proc.stderr, str(out), "cannot be written", "cut short")
    with pytest.raises(BadInputError, match="truncated or corrupt"):
        list(FlightLogReader(out).messages())
    assert recover(out, tmp_path / "recovered.mcap")["messages"] > 0
    assert leftovers(tmp_path) == []


def test_an_output_on_a_read_only_disk_is_one_line(tmp_path: Path) -> None:
    command = " ".join(cli("target", "-o", "$D/marker.png"))
    out = _small_tmpfs(tmp_path, f'mount -o remount,ro "$D" || exit 99\n{command} 2>"$D/../err"; echo "rc=$?"')
    assert out.splitlines() == ["rc=1"], out
    one_line_error(1, (tmp_path / "err").read_text(), "marker.png", "cannot be written", "Read-only file system")
