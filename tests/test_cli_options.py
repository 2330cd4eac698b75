"""Train stages' command lines come from their config dataclasses: one source for flags, defaults and help."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from test_cli import assert_one_line_error, run

from mghdata.cli.options import build_config, field_docs, read_config
from mghdata.errors import BadArgumentError


@dataclass(frozen=True)
class Toy:
    output: str
    steps: int = 3
    """Updates to make."""
    rate: float = 0.5
    hidden: tuple[int, ...] = (8, 8)
    name: str | None = None
    """Optional name."""


def test_field_docstrings_are_read_from_the_class_and_its_bases() -> None:
    from train.mgh import MghConfig

    assert field_docs(Toy) == {"steps": "Updates to make.", "name": "Optional name."}
    docs = field_docs(MghConfig)
    assert "real_samples" in docs and "bc_weight" in docs  # its own field and one of DDPGConfig's


def test_a_config_file_refuses_unknown_keys_and_wrong_types(tmp_path: Path) -> None:
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({"steps": 5, "stpes": 6, "lr": 1}))
    with pytest.raises(BadArgumentError, match="unknown settings lr, stpes"):
        read_config(Toy, config)
    config.write_text(yaml.safe_dump({"steps": "five"}))
    with pytest.raises(BadArgumentError, match="c.yaml: steps: expected an integer, got .five."):
        read_config(Toy, config)
    config.write_text(yaml.safe_dump({"steps": 5, "rate": 1, "hidden": [4], "name": None, "provenance": {}}))
    assert build_config(Toy, config, {"steps": None, "rate": 0.25}, output="o") == Toy("o", 5, 0.25, (4,), None)


def test_train_help_shows_the_dataclass_defaults_and_the_shared_flags(capsys: pytest.CaptureFixture) -> None:
    from train.gan import GanConfig

    for stage in ("gan", "ddpg", "bc", "ppo", "a2c", "a3c", "adqn"):
        code, out, _ = run(capsys, "train", stage, "--help")
        assert code == 0, stage
        for flag in ("--steps", "--seed", "--device", "--config", "--resume", "--overwrite", "--output"):
            assert flag in out, (stage, flag)
    _, out, _ = run(capsys, "train", "gan", "--help")
    words = " ".join(out.replace("│", " ").split())  # the help's text without rich's box and line breaks
    assert f"(default: {GanConfig.__dataclass_fields__['batch_size'].default})" in words


def test_the_train_group_lists_exactly_the_stages_it_loads_on_demand() -> None:
    from mghdata.cli.app import TRAIN_STAGES
    from mghdata.cli.train import stages

    assert sorted(c.name for c in stages.registered_commands) == sorted(TRAIN_STAGES)


def test_an_unknown_config_key_is_one_line_naming_it(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    config = tmp_path / "bc.yaml"
    config.write_text("epochs: 2\nepoch_count: 3\n")
    code, _, err = run(capsys, "train", "bc", "--dataset", str(tmp_path), "-o", str(tmp_path / "run"),
                       "--config", str(config))
    assert_one_line_error(code, err, "bc.yaml", "epoch_count")
    assert not (tmp_path / "run").exists()


def test_resume_without_a_checkpoint_is_one_line(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    code, _, err = run(capsys, "train", "a2c", "--env", "CartPole-v1", "-o", str(tmp_path / "none"), "--resume")
    assert_one_line_error(code, err, "none")
