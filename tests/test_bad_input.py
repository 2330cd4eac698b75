"""Every bad input, across the commands, ends in one clean line naming the file (exit 1; a mistyped command line:
the usage line and one error line, exit 2), never a traceback, and leaves its inputs as they were and no output.

The cases are a table over damaged copies of one small world, made once for the module: a 3-episode recording,
its LeRobot dataset, a one-step world model and run folders to resume. The CLI runs in this process (the
import of torch is paid once); a few cases run as real processes, for exit codes, signals and native aborts.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from conftest import shared_data
from mghdata.cli import main

MGHDATA = [sys.executable, "-m", "mghdata.cli"]


@dataclass(frozen=True)
class Case:
    """``mghdata ARGS``: ``{name}`` is a file of the world, ``{out}`` a fresh path that must stay unmade."""

    args: str
    words: tuple[str, ...] = ()
    code: int = 1

    @property
    def id(self) -> str:
        return self.args.replace("{", "").replace("}", "").replace(" -o out", "")[:70]


def _flip(data: bytes, at: int, width: int = 64) -> bytes:
    return data[:at] + bytes(b ^ 0xFF for b in data[at:at + width]) + data[at + width:]


def _edit_json(path: Path, **changes: object) -> None:
    info = json.loads(path.read_text())
    path.write_text(json.dumps({**info, **changes}))


def _fake_run(root: Path, cfg: object, trainer: bytes | None) -> Path:
    """A run folder as far as ``--resume`` reads it before the trainer checkpoint: config.yaml and trainer.pt."""
    from train.run import config_dict, input_hash

    dataset = getattr(cfg, "dataset", None)
    provenance = {"dataset_hash": input_hash(dataset)} if dataset else {}
    (root / "checkpoints").mkdir(parents=True)
    (root / "config.yaml").write_text(yaml.safe_dump({**config_dict(cfg), "provenance": provenance}))
    if trainer is not None:
        (root / "checkpoints" / "trainer.pt").write_bytes(trainer)
    return root


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    import torch

    from mghdata.lerobot.bridge import mcap_to_lerobot
    from mghdata.log.copy import copy_log
    from mghdata.log.reader import FlightLogReader
    from mghdata.quadroom.pilots import ExpertPilot
    from mghdata.quadroom.room import CameraSpec
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad
    from train.bc import BCConfig
    from train.gan import GanConfig
    from train.gan import train as train_gan
    from train.mgh import MghConfig
    from train.ppo import PPOConfig

    root = tmp_path_factory.mktemp("world")
    w: dict[str, Path] = {}
    log = w["log"] = root / "ok.mcap"
    record(SimQuad(SimConfig(camera=CameraSpec(64, 48), camera_fps=5.0)), ExpertPilot(), log, RecordBudget(episodes=3),
           seed=1, progress=False)
    ds = w["ds"] = root / "ds"
    mcap_to_lerobot(log, ds, image_size=16, progress=False)
    gan = w["gan"] = Path(train_gan(GanConfig(dataset=str(ds), output=str(root / "gan"), model="mse", epochs=1,
                                              width=8, batch_size=16, eval_pairs=8), progress=False))
    data = log.read_bytes()

    def file(name: str, content: bytes) -> None:
        w[name] = root / name
        w[name].write_bytes(content)

    file("cut100.mcap", data[:100])
    file("half.mcap", data[: len(data) // 2])
    file("cut_summary.mcap", data[:-150])  # inside the summary: the cut that made convert abort (exit 134)
    file("flipped.mcap", _flip(data, len(data) // 2))
    file("empty.mcap", b"")
    file("magic_only.mcap", data[:8])
    file("png.mcap", shared_data("markers", "opencv_aruco", "marker23.png").read_bytes())
    w["no_camera.mcap"] = shared_data("mcap", "conformance", "TenMessages", "TenMessages.mcap")
    w["missing.mcap"] = root / "missing.mcap"
    w["folder.mcap"] = root / "folder.mcap"
    w["folder.mcap"].mkdir()

    def hostile(name: str, rewrite: object) -> None:  # a well-formed MCAP whose messages are not ours
        w[name] = root / name
        copy_log(FlightLogReader(log), w[name], rewrite)

    hostile("no_fields.mcap", lambda m: b'{"hello": 1}' if m.encoding == "json" else m.data)
    hostile("not_json.mcap", lambda m: b"\xff\xfe" if m.topic == "/vehicle/state" else m.data)
    hostile("bad_image.mcap", lambda m: b"\x0a\x05garbage" if m.topic == "/camera/image" else m.data)

    def dataset(name: str, damage: object) -> None:
        w[name] = root / name
        shutil.copytree(ds, w[name])
        damage(w[name])

    parquet = "data/chunk-000/file-000.parquet"
    dataset("ds_cut_parquet", lambda d: os.truncate(d / parquet, 500))
    dataset("ds_no_parquet", lambda d: (d / parquet).unlink())
    dataset("ds_not_parquet", lambda d: (d / parquet).write_text("not parquet"))
    dataset("ds_cut_episodes", lambda d: os.truncate(d / "meta/episodes/chunk-000/file-000.parquet", 300))
    dataset("ds_bad_json", lambda d: (d / "meta/info.json").write_text('{"codebase_version": "v3.0", '))
    dataset("ds_no_info", lambda d: (d / "meta/info.json").unlink())
    dataset("ds_features_list", lambda d: _edit_json(d / "meta/info.json", features=[1, 2]))
    dataset("ds_fps_text", lambda d: _edit_json(d / "meta/info.json", fps="fast"))
    dataset("ds_version", lambda d: _edit_json(d / "meta/info.json", codebase_version="v9.9"))
    dataset("ds_data_path", lambda d: _edit_json(d / "meta/info.json", data_path="data/{nonsense}.parquet"))

    trainer = (gan / "checkpoints" / "trainer.pt").read_bytes()
    pickle = root / "pickle.pt"
    torch.save({"hook": os.system}, pickle)  # asks torch.load to import os.system: refused by weights_only
    listed = root / "list.pt"
    torch.save([1, 2, 3], listed)

    def gan_run(name: str, damage: object) -> None:
        w[name] = root / name
        shutil.copytree(gan, w[name])
        damage(w[name])

    gan_run("gan_cut_trainer", lambda r: (r / "checkpoints/trainer.pt").write_bytes(trainer[:1000]))
    gan_run("gan_pickle_trainer", lambda r: shutil.copy(pickle, r / "checkpoints/trainer.pt"))
    gan_run("gan_list_trainer", lambda r: shutil.copy(listed, r / "checkpoints/trainer.pt"))
    gan_run("gan_cut_weights", lambda r: os.truncate(r / "checkpoints/generator.safetensors", 100))
    gan_run("gan_bad_sidecar", lambda r: (r / "checkpoints/generator.json").write_text("[1, 2"))
    gan_run("gan_no_config", lambda r: (r / "config.yaml").unlink())
    def pendulum(name: str) -> PPOConfig:
        return PPOConfig(env="Pendulum-v1", scenario=None, steps=256, update_every=64, num_envs=2,
                         output=str(root / name))

    w["ppo_cut_trainer"] = _fake_run(root / "ppo_cut_trainer", pendulum("ppo_cut_trainer"), trainer[:1000])
    w["ppo_pickle_trainer"] = _fake_run(root / "ppo_pickle_trainer", pendulum("ppo_pickle_trainer"),
                                        pickle.read_bytes())
    w["ppo_no_trainer"] = _fake_run(root / "ppo_no_trainer", pendulum("ppo_no_trainer"), None)
    w["ddpg_cut_trainer"] = _fake_run(root / "ddpg_cut_trainer", MghConfig(
        dataset=str(ds), output=str(root / "ddpg_cut_trainer"), variant="ddpg"), trainer[:1000])
    w["bc_cut_trainer"] = _fake_run(root / "bc_cut_trainer", BCConfig(
        dataset=str(ds), output=str(root / "bc_cut_trainer")), trainer[:1000])
    w["not_a_run"] = root / "not_a_run"
    w["not_a_run"].mkdir()
    return w


CASES = [
    # A mistyped or incomplete command line: the usage line and one error line, exit 2.
    Case("info --nope", ("No such option: --nope",), code=2),
    Case("record --samples", ("'--samples' requires an argument",), code=2),
    Case("convert {log}", ("Missing option",), code=2),
    Case("dataset recover", ("Missing argument",), code=2),
    Case("dataset subsample {ds} --samples many -o {out}", ("Invalid value for '--samples'",), code=2),
    Case("train gan --epochs 3", ("No such option: --epochs",), code=2),
    Case("eval nosuch", ("No such command 'nosuch'",), code=2),
    Case("sim tactical --seed", ("'--seed' requires an argument",), code=2),
    # Flight logs that are missing, of another kind, cut short or damaged.
    Case("info {missing.mcap}", ("missing.mcap", "no such file")),
    Case("info {folder.mcap}", ("folder.mcap", "not a LeRobot dataset")),
    Case("info {empty.mcap}", ("empty.mcap", "an empty file")),
    Case("info {png.mcap}", ("png.mcap", "a PNG image")),
    Case("info {cut100.mcap}", ("cut100.mcap", "truncated", "recover")),
    Case("info {magic_only.mcap}", ("magic_only.mcap", "ends without its footer")),
    Case("info {half.mcap}", ("half.mcap", "cut short")),
    Case("info {cut_summary.mcap}", ("cut_summary.mcap", "truncated")),
    Case("info {flipped.mcap}", ("flipped.mcap", "corrupt")),
    Case("dataset info {half.mcap}", ("half.mcap", "truncated")),
    Case("dataset validate {half.mcap}", ("half.mcap", "truncated")),
    Case("dataset validate {no_fields.mcap}", ("no_fields.mcap", "not a flight log")),
    Case("dataset validate {not_json.mcap}", ("not_json.mcap", "/vehicle/state", "not JSON")),
    Case("convert {cut100.mcap} --to lerobot -o {out}", ("cut100.mcap", "truncated")),
    Case("convert {half.mcap} --to lerobot -o {out}", ("half.mcap", "truncated")),
    Case("convert {cut_summary.mcap} --to lerobot -o {out}", ("cut_summary.mcap", "truncated")),
    Case("convert {flipped.mcap} --to lerobot -o {out}", ("flipped.mcap", "corrupt")),
    Case("convert {no_fields.mcap} --to lerobot -o {out}", ("no_fields.mcap", "not a flight log")),
    Case("convert {bad_image.mcap} --to lerobot -o {out}", ("bad_image.mcap", "foxglove.CompressedImage")),
    Case("convert {no_camera.mcap} --to lerobot -o {out}", ("TenMessages.mcap", "camera")),
    Case("convert {png.mcap} --to mcap -o {out}", ("png.mcap", "LeRobot dataset folder")),
    Case("dataset recover {cut100.mcap} -o {out}", ("cut100.mcap", "nothing to salvage")),
    Case("dataset recover {magic_only.mcap} -o {out}", ("magic_only.mcap", "nothing to salvage")),
    Case("dataset recover {empty.mcap} -o {out}", ("empty.mcap", "not an MCAP file")),
    Case("dataset recover {missing.mcap} -o {out}", ("missing.mcap", "no such file")),
    Case("dataset relabel {half.mcap} -o {out}", ("half.mcap", "truncated")),
    Case("dataset relabel {bad_image.mcap} -o {out}", ("bad_image.mcap", "foxglove.CompressedImage")),
    Case("sim tactical --from-log {cut100.mcap}", ("cut100.mcap", "truncated")),
    Case("sim tactical --from-log {log}", ("ok.mcap",)),
    # LeRobot datasets with a damaged file.
    Case("info {ds_cut_parquet}", ("file-000.parquet", "unreadable parquet file")),
    Case("info {ds_not_parquet}", ("file-000.parquet", "unreadable parquet file")),
    Case("info {ds_cut_episodes}", ("file-000.parquet", "unreadable episode metadata")),
    Case("info {ds_bad_json}", ("info.json", "corrupt meta/info.json")),
    Case("info {ds_no_info}", ("ds_no_info", "no meta/info.json")),
    Case("info {ds_features_list}", ("info.json", "features must be")),
    Case("info {ds_fps_text}", ("info.json", "fps must be")),
    Case("info {ds_version}", ("info.json", "v9.9")),
    Case("dataset validate {ds_bad_json}", ("info.json", "corrupt")),
    Case("dataset subsample {ds_cut_parquet} --samples 20 -o {out}", ("file-000.parquet", "unreadable")),
    Case("dataset split {ds_cut_parquet} -o {out}", ("file-000.parquet", "unreadable")),
    Case("dataset merge {ds} {ds_cut_parquet} -o {out}", ("file-000.parquet", "unreadable")),
    Case("dataset merge {ds} {ds_fps_text} -o {out}", ("info.json", "fps must be")),
    Case("dataset relabel {ds_not_parquet} -o {out}", ("file-000.parquet", "unreadable")),
    Case("convert {ds_cut_parquet} --to mcap -o {out}", ("file-000.parquet", "unreadable")),
    Case("convert {ds_no_parquet} --to mcap -o {out}", ("ds_no_parquet", "missing")),
    Case("convert {ds_data_path} --to mcap -o {out}", ("ds_data_path", "data_path")),
    # Runs to resume or to read, with a damaged or hostile checkpoint.
    Case("train gan --resume --steps 2 -o {gan_cut_trainer}", ("trainer.pt", "damaged or unsafe")),
    Case("train gan --resume --steps 2 -o {gan_pickle_trainer}", ("trainer.pt", "asks for Python objects")),
    Case("train gan --resume --steps 2 -o {gan_list_trainer}", ("trainer.pt", "not a mapping")),
    Case("train gan --resume -o {gan_no_config}", ("gan_no_config", "not a run folder")),
    Case("train gan --dataset {ds_cut_parquet} -o {out}", ("file-000.parquet", "unreadable")),
    Case("train ppo --resume -o {ppo_cut_trainer}", ("trainer.pt", "damaged or unsafe")),
    Case("train ppo --resume -o {ppo_pickle_trainer}", ("trainer.pt", "asks for Python objects")),
    Case("train ppo --resume -o {ppo_no_trainer}", ("ppo_no_trainer", "no checkpoint to resume")),
    Case("train ddpg --resume -o {ddpg_cut_trainer}", ("trainer.pt", "damaged or unsafe")),
    Case("train bc --resume -o {bc_cut_trainer}", ("ds", "tactical")),
    Case("train bc --resume -o {not_a_run}", ("not_a_run", "not a run folder")),
    Case("eval homography --world-model {gan_cut_weights} --dataset {ds} -o {out}", ("generator.safetensors",)),
    Case("eval homography --world-model {gan_bad_sidecar} --dataset {ds} -o {out}", ("generator.json",)),
    Case("eval homography --world-model {gan} --dataset {ds_cut_parquet} -o {out}", ("file-000.parquet",)),
    Case("eval policy {gan}", ("gan", "policy")),
    Case("record --pilot policy:{gan_cut_weights} --episodes 1 -o {out}", ("gan_cut_weights",)),
]


def _digest(path: Path) -> str:
    """The content of a file or folder, so a case can show it left its inputs as they were."""
    h = hashlib.sha256()
    for p in sorted([path] if path.is_file() else path.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(path.parent)).encode() + p.read_bytes())
    return h.hexdigest()


def _run(capsys: pytest.CaptureFixture, args: list[str]) -> tuple[int, str]:
    sys.argv = ["mghdata", *args]
    with pytest.raises(SystemExit) as exit_info:
        main()
    return exit_info.value.code, capsys.readouterr().err


def test_the_table_covers_every_command_group() -> None:
    commands = {c.args.split()[0] if c.args.split()[0] in ("info", "convert", "record") else
                " ".join(c.args.split()[:2]) for c in CASES}
    assert len(CASES) >= 60 and len({c.args for c in CASES}) == len(CASES)
    for command in ("info", "convert", "record", "dataset recover", "dataset validate", "dataset relabel",
                    "dataset subsample", "dataset merge", "dataset split", "train gan", "train ppo", "train ddpg",
                    "train bc", "eval homography", "eval policy", "sim tactical"):
        assert command in commands, command


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_clean_line(case: Case, world: dict[str, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # a command that writes by default (sim's replay) writes here
    out = tmp_path / "out"
    args = [a.format(**{k.replace(".", "_"): v for k, v in world.items()}, out=out)
            for a in case.args.replace(".mcap}", "_mcap}").split()]
    inputs = [world[k] for k in world if "{" + k + "}" in case.args and world[k].exists()]
    before = {p: _digest(p) for p in inputs}
    code, err = _run(capsys, args)
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    if case.code == 2:
        assert code == 2 and len(lines) == 2 and lines[0].startswith("Usage: mghdata"), err
    else:
        assert code == 1 and len(lines) == 1, err
    assert lines[-1].startswith("error: "), err
    for word in case.words:
        assert word in lines[-1], (word, lines[-1])
    assert {p: _digest(p) for p in inputs} == before, "an input changed"
    assert not any(p.name.startswith(("out", ".out")) for p in tmp_path.iterdir()), "an output was left"


def test_a_failed_file_operation_is_one_line_naming_the_file(capsys: pytest.CaptureFixture,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import dataset_tools.info

    def read_only(path: object) -> dict:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), "/mnt/ro/summary.json")

    monkeypatch.setattr(dataset_tools.info, "info", read_only)
    code, err = _run(capsys, ["info", "anything.mcap"])
    assert code == 1 and err.strip() == "error: /mnt/ro/summary.json: Read-only file system"


def test_a_bug_keeps_its_traceback_and_says_it_is_a_bug(capsys: pytest.CaptureFixture,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import dataset_tools.info

    def buggy(path: object) -> dict:
        return {}["no such key"]

    monkeypatch.setattr(dataset_tools.info, "info", buggy)
    code, err = _run(capsys, ["info", "anything.mcap"])
    assert code == 1 and "Traceback" in err and "KeyError" in err
    assert err.strip().splitlines()[-1].startswith("error: this is a bug in mghdata")


def _process(*args: str | Path, **kwargs: object) -> subprocess.CompletedProcess:
    return subprocess.run([*MGHDATA, *map(str, args)], capture_output=True, text=True, timeout=120, **kwargs)


def test_in_a_real_process_exit_codes_are_2_and_1_and_a_cut_log_converts_to_one_line(
        world: dict[str, Path], tmp_path: Path) -> None:
    usage = _process("info", "--nope")
    assert usage.returncode == 2 and usage.stderr.strip().splitlines()[-1].startswith("error: No such option")
    proc = _process("convert", world["cut_summary.mcap"], "--to", "lerobot", "-o", tmp_path / "ds")
    assert proc.returncode == 1, proc.stderr  # this cut once ended in pyarrow's abort at shutdown (exit 134)
    assert len(proc.stderr.strip().splitlines()) == 1 and "cut_summary.mcap" in proc.stderr, proc.stderr
    assert not list(tmp_path.iterdir())


def test_sigterm_stops_a_command_like_ctrl_c(world: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "ds"
    proc = subprocess.Popen([*MGHDATA, "convert", str(world["log"]), "--to", "lerobot", "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while (not [p for p in tmp_path.iterdir() if not p.name.endswith(".lock")] and proc.poll() is None
           and time.monotonic() < deadline):
        time.sleep(0.05)  # until the conversion has begun writing its staging folder
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (130, 0), err  # 0: it finished before the signal came
    assert "Traceback" not in err
    if proc.returncode == 130:
        assert not list(tmp_path.iterdir()), "the staging folder was left behind"
