"""The command line: every bad input is one line naming the file and the problem, exit 1, no traceback."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import shared_data
from mghdata.cli import main


def run(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    sys.argv = ["mghdata", *args]
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


def assert_one_line_error(code: int, err: str, *words: str) -> None:
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_help_shows_examples(capsys: pytest.CaptureFixture) -> None:
    for command in (["record"], ["convert"], ["info"], ["demo"], ["dataset", "subsample"], ["dataset", "recover"]):
        code, out, _ = run(capsys, *command, "--help")
        assert code == 0 and "Example" in out, command


def test_missing_file(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    code, _, err = run(capsys, "info", str(tmp_path / "missing.mcap"))
    assert_one_line_error(code, err, "missing.mcap", "no such file")


def test_png_named_mcap(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    fake = tmp_path / "flight.mcap"
    shutil.copy(shared_data("markers", "opencv_aruco", "marker23.png"), fake)
    for command in (["info", str(fake)], ["convert", str(fake), "--to", "lerobot", "-o", str(tmp_path / "ds")]):
        code, _, err = run(capsys, *command)
        assert_one_line_error(code, err, "flight.mcap", "PNG")
    assert not (tmp_path / "ds").exists()


def test_truncated_log(capsys: pytest.CaptureFixture, sim_log: Path, tmp_path: Path) -> None:
    cut, data = tmp_path / "cut.mcap", sim_log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # a cut after complete chunks (a 40 KB stub has none to salvage)
    code, _, err = run(capsys, "convert", str(cut), "--to", "lerobot", "-o", str(tmp_path / "ds"))
    assert_one_line_error(code, err, "cut.mcap", "truncated", "recover")
    code, out, _ = run(capsys, "dataset", "recover", str(cut), "-o", str(tmp_path / "fixed.mcap"))
    assert code == 0 and (tmp_path / "fixed.mcap").exists()


def test_mcap_without_camera(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    path = shared_data("mcap", "conformance", "TenMessages", "TenMessages.mcap")
    code, _, err = run(capsys, "convert", str(path), "--to", "lerobot", "-o", str(tmp_path / "ds"))
    assert_one_line_error(code, err, "TenMessages.mcap", "camera")


def test_lerobot_folder_with_missing_parquet(capsys: pytest.CaptureFixture, quad_dataset: Path,
                                             tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(quad_dataset, broken)
    next((broken / "data").rglob("*.parquet")).unlink()
    code, _, err = run(capsys, "convert", str(broken), "--to", "mcap", "-o", str(tmp_path / "x.mcap"))
    assert_one_line_error(code, err, "broken", "missing", ".parquet")
    code, _, err = run(capsys, "dataset", "validate", str(broken))
    assert code == 1 and "missing file data/" in err


def test_impossible_arguments(capsys: pytest.CaptureFixture, sim_log: Path, tmp_path: Path) -> None:
    code, _, err = run(capsys, "record", "--samples", "0", "-o", str(tmp_path / "a.mcap"))
    assert_one_line_error(code, err, "positive")
    code, _, err = run(capsys, "record", "--samples", "5", "--camera-size", "3x3", "-o", str(tmp_path / "a.mcap"))
    assert_one_line_error(code, err, "too small")
    code, _, err = run(capsys, "convert", str(sim_log), "--to", "lerobot", "--image-size", "3",
                       "-o", str(tmp_path / "ds"))
    assert_one_line_error(code, err, "image-size")
    code, _, err = run(capsys, "record", "--samples", "5", "--pilot", "autopilot", "-o", str(tmp_path / "a.mcap"))
    assert_one_line_error(code, err, "unknown pilot")
    assert not (tmp_path / "a.mcap").exists() and not (tmp_path / "ds").exists()


def test_existing_output_is_not_overwritten(capsys: pytest.CaptureFixture, sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"precious")
    code, _, err = run(capsys, "record", "--episodes", "1", "-o", str(out))
    assert_one_line_error(code, err, "taken.mcap", "--overwrite")
    assert out.read_bytes() == b"precious"
    code, _, _ = run(capsys, "record", "--episodes", "1", *("--camera-size", "32x24", "--camera-fps", "5"),
                     "-o", str(out), "--overwrite")
    assert code == 0 and out.read_bytes() != b"precious"


def test_full_pipeline_through_the_cli(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    log, ds, back = tmp_path / "f.mcap", tmp_path / "ds", tmp_path / "back.mcap"
    assert run(capsys, "record", "--episodes", "3", "--seed", "1", "--camera-size", "64x48", "--camera-fps", "5",
               "-o", str(log))[0] == 0
    assert run(capsys, "convert", str(log), "--to", "lerobot", "--image-size", "16", "-o", str(ds))[0] == 0
    code, out, _ = run(capsys, "info", str(ds))
    assert code == 0 and "episodes: 3" in out
    assert run(capsys, "dataset", "validate", str(ds))[0] == 0
    assert run(capsys, "convert", str(ds), "--to", "mcap", "-o", str(back))[0] == 0
    assert run(capsys, "dataset", "validate", str(back))[0] == 0
    assert run(capsys, "target", "-o", str(tmp_path / "target.png"), "--pixels", "400")[0] == 0


def test_user_error_in_a_real_process_has_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "mghdata.cli", "info", str(tmp_path / "nope.mcap")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"error: {tmp_path / 'nope.mcap'}: no such file"


def test_demo_runs_end_to_end(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    code, out, _ = run(capsys, "demo", "-o", str(tmp_path / "demo"), "--samples", "150", "--gan-epochs", "1",
                       "--real-samples", "30")
    assert code == 0, out
    assert "homography error" in out and "success" in out and "done:" in out
    for name in ("flights/room.mcap", "datasets/room/meta/info.json", "runs/gan/checkpoints/generator.safetensors",
                 "reports/gan/report.html", "runs/mgh/checkpoints/policy.safetensors", "reports/mgh/metrics.json"):
        assert (tmp_path / "demo" / name).exists(), name


def test_eval_study_applies_a_config_file_to_every_run_but_keeps_its_own_settings(
        capsys: pytest.CaptureFixture, quad_dataset: Path, gan_run: Path, tmp_path: Path) -> None:
    import yaml

    work = tmp_path / "work"
    work.mkdir()
    (work / "data-100").symlink_to(quad_dataset)
    (work / "gan-100").symlink_to(gan_run)
    tiny = {"pretrain_updates": 10, "updates_per_episode": 5, "encoder_epochs": 1, "model_rollouts": 4,
            "horizon": 2, "gan_batch": 8, "eval_every": 30, "eval_episodes": 2, "max_steps": 30, "batch_size": 32,
            "hidden": [32, 32]}
    config = tmp_path / "study.yaml"
    config.write_text(yaml.safe_dump({**tiny, "policy_average": 0.002, "seed": 7, "real_samples": 5}))
    code, out, err = run(capsys, "eval", "study", "--dataset", str(quad_dataset), "-o", str(tmp_path / "s"), "--rq1",
                         "--sizes", "100", "--seeds", "1", "--real-samples", "30", "--jobs", "1", "--work", str(work),
                         "--config", str(config))
    assert code == 0, err
    ran = yaml.safe_load((tmp_path / "s" / "runs" / "mgh-100-seed0" / "config.yaml").read_text())
    assert ran["policy_average"] == 0.002 and ran["pretrain_updates"] == 10  # the file's settings
    assert ran["seed"] == 0 and ran["real_samples"] == 30  # the study's own


def test_eval_study_names_a_bad_sizes_list(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    code, _, err = run(capsys, "eval", "study", "--dataset", str(tmp_path), "-o", str(tmp_path / "s"), "--rq2",
                       "--sizes", "2K,5K")
    assert_one_line_error(code, err, "--sizes must be a comma-separated list of integers, got '2K,5K'")
