"""Every value is checked at the edge: a wrong type or an impossible value in a flag, a config file or a scenario
file is one line naming the option or the key (and the file), exit 1, nothing written; and the validator itself."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, Literal

import pytest
import typer
import yaml
from test_cli import assert_one_line_error, run

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.schema import (
    NON_NEGATIVE,
    Bounds,
    Discount,
    PositiveFloat,
    PositiveInt,
    Probability,
    Seed,
    check,
    check_config,
    check_fields,
    check_fits,
    constrained,
    describe,
    machine_memory,
)

# --- hostile values on the command line --------------------------------------------------------------------

OUT = "OUT"
"""Replaced by a path in the test's folder: the output each case must leave unwritten."""

HOMOGRAPHY = ["eval", "homography", "--dataset", "DATA", "--world-model", "DATA", "-o", OUT]
DDPG = ["train", "ddpg", "--dataset", "DATA", "-o", OUT]
BC = ["train", "bc", "--dataset", "DATA", "-o", OUT]
PPO = ["train", "ppo", "-o", OUT]
GAN = ["train", "gan", "--dataset", "DATA", "-o", OUT]
A2C = ["train", "a2c", "-o", OUT]

FLAG_CASES = [
    (["record", "-o", OUT, "--seed", "-1"], "--seed", "integer in [0, 4294967295]"),
    (["record", "-o", OUT, "--seed", str(2**32)], "--seed"),
    (["record", "-o", OUT, "--samples", "0"], "--samples", "positive integer"),
    (["record", "-o", OUT, "--episodes", "-3"], "--episodes"),
    (["record", "-o", OUT, "--duration", "0"], "--duration", "positive number"),
    (["record", "-o", OUT, "--duration", "nan"], "--duration"),
    (["record", "-o", OUT, "--samples", "5", "--max-steps", "0"], "--max-steps"),
    (["record", "-o", OUT, "--samples", "5", "--camera-size", "100000x100000"], "--camera-size", "65,500"),
    (["record", "-o", OUT, "--samples", "5", "--camera-size", "4x4"], "--camera-size", "too small"),
    (["record", "-o", OUT, "--samples", "5", "--camera-size", "big"], "--camera-size", "320x240"),
    (["record", "-o", OUT, "--samples", "5", "--camera-fps", "0"], "--camera-fps"),
    (["record", "-o", OUT, "--samples", "5", "--wind", "-1"], "--wind", "non-negative"),
    (["record", "-o", OUT, "--samples", "5", "--gust", "-0.5"], "--gust"),
    (["record", "-o", OUT, "--source", "tactical", "--num-envs", "0"], "--num-envs"),
    (["record", "-o", OUT, "--source", "tactical", "--num-envs", "1000000"], "--num-envs", "4096"),
    (["record", "-o", OUT, "--source", "tactical", "--image-every", "-1"], "--image-every"),
    (["target", "-o", "OUT.txt"], "out.txt", ".png"),
    (["target", "-o", "OUT.png", "--pixels", "50"], "--pixels", ">= 100"),
    (["target", "-o", "OUT.png", "--pixels", "1000000"], "--pixels 1000000", "GiB"),
    ([*HOMOGRAPHY, "--tau", "-1"], "--tau", "positive number"),
    ([*HOMOGRAPHY, "--tau", "0"], "--tau"),
    ([*HOMOGRAPHY, "--tau", "inf"], "--tau"),
    ([*HOMOGRAPHY, "--min-inliers", "-1"], "--min-inliers", ">= 4"),
    ([*HOMOGRAPHY, "--min-inliers", "3"], "--min-inliers"),
    ([*HOMOGRAPHY, "--upscale", "0"], "--upscale", "[1, 16]"),
    ([*HOMOGRAPHY, "--upscale", "1000"], "--upscale"),
    ([*HOMOGRAPHY, "--pairs", "0"], "--pairs"),
    ([*HOMOGRAPHY, "--study", "100", "--steps", "0"], "--steps"),
    (["eval", "policy", "DATA", "--episodes", "0"], "--episodes"),
    (["eval", "tactical", "DATA", "-o", OUT, "--episodes", "0"], "--episodes"),
    (["eval", "tactical", "DATA", "-o", OUT, "--smoothing", "-2"], "--smoothing"),
    (["eval", "coverage", "-o", OUT, "--baseline-runs", "0"], "--baseline-runs"),
    (["eval", "study", "--dataset", "DATA", "-o", OUT, "--seeds", "0"], "--seeds"),
    (["eval", "study", "--dataset", "DATA", "-o", OUT, "--real-samples", "0"], "--real-samples"),
    (["eval", "study", "--dataset", "DATA", "-o", OUT, "--jobs", "0"], "--jobs"),
    (["demo", "-o", OUT, "--samples", "0"], "--samples"),
    (["demo", "-o", OUT, "--real-samples", "0"], "--real-samples"),
    (["demo", "-o", OUT, "--gan-epochs", "0"], "--gan-epochs"),
    (["dataset", "subsample", "DATA", "-o", OUT, "--samples", "10", "--seed", "-1"], "--seed"),
    (["dataset", "split", "DATA", "-o", OUT, "--seed", "-1"], "--seed"),
    (["sim", "tactical", "--seed", "-1"], "--seed"),
    (["sim", "tactical", "--max-steps", "0"], "--max-steps"),
    (["sim", "tactical", "--from-log", "DATA", "--episode", "-1"], "--episode"),
    (["emulate", "tello", "--loss", "1"], "--loss", "[0, 1)"),
    (["emulate", "tello", "--port", "70000"], "--port", "65535"),
    (["emulate", "tello", "--latency", "-1"], "--latency"),
    (["emulate", "tello", "--video-stall-for", "0", "--video-stall-after", "1"], "--video-stall-for"),
    ([*DDPG, "--real-samples", "0"], "--real-samples", "positive integer"),
    ([*DDPG, "--steps", "-5"], "--real-samples"),
    ([*DDPG, "--horizon", "0"], "--horizon"),
    ([*DDPG, "--eval-every", "0"], "--eval-every"),
    ([*DDPG, "--eval-episodes", "0"], "--eval-episodes"),
    ([*DDPG, "--seed", "-1"], "--seed"),
    ([*DDPG, "--variant", "ppo"], "--variant", "'mgh'"),
    ([*BC, "--epochs", "0"], "--epochs"),
    ([*BC, "--val-fraction", "1"], "--val-fraction", "[0, 1)"),
    ([*BC, "--heads", "three"], "--heads", "'four-worker'"),
    ([*BC, "--device", "tpu"], "--device", "'cuda'"),
    ([*PPO, "--steps", "0"], "--steps"),
    ([*PPO, "--num-envs", "0"], "--num-envs"),
    ([*PPO, "--workers", "0"], "--workers"),
    ([*PPO, "--algo", "three-worker"], "--algo"),
    ([*PPO, "--critic", "global"], "--critic", "'central'"),
    ([*GAN, "--batch-size", "1"], "--batch-size", ">= 2"),
    ([*GAN, "--steps", "0"], "--steps"),
    ([*GAN, "--model", "vae"], "--model"),
    ([*A2C, "--workers", "0"], "--workers"),
    ([*A2C, "--lr", "0"], "--lr"),
    ([*A2C, "--gamma", "1.5"], "--gamma", "(0, 1]"),
    ([*A2C, "--uavs", "0"], "--uavs"),
    ([*A2C, "--reward", "money"], "--reward"),
    (["train", "adqn", "-o", OUT, "--entropy-coef", "-1"], "--entropy-coef"),
    (["train", "a3c", "-o", OUT, "--update-every", "0"], "--update-every"),
]


def _args(args: list[str], tmp_path: Path) -> list[str]:
    return [a.replace(OUT, str(tmp_path / "out")).replace("DATA", str(tmp_path / "data")) for a in args]


@pytest.mark.parametrize("case", FLAG_CASES, ids=lambda case: " ".join(case[0][:2] + case[0][-2:]))
def test_a_hostile_flag_is_one_line_naming_the_option(case: tuple, capsys: pytest.CaptureFixture,
                                                      tmp_path: Path) -> None:
    args, *words = case
    (tmp_path / "data").mkdir()
    code, _, err = run(capsys, *_args(args, tmp_path))
    assert code == 1
    assert_one_line_error(code, err, *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]  # nothing written, the input untouched


def test_a_camera_larger_than_the_machine_can_hold_says_the_limit(capsys: pytest.CaptureFixture,
                                                                 tmp_path: Path) -> None:
    side = math.isqrt(machine_memory() // 16 // 3) + 100
    if side > 65_500:
        pytest.skip("this machine holds any frame JPEG allows")
    code, _, err = run(capsys, "record", "-o", str(tmp_path / "x.mcap"), "--samples", "3", "--camera-size",
                       f"{side}x{side}")
    assert_one_line_error(code, err, "--camera-size", "GiB", "this machine allows")
    assert not list(tmp_path.iterdir())


# --- config files ------------------------------------------------------------------------------------------

CONFIG_CASES = [
    (DDPG, {"real_samples": "abc"}, "real_samples", "positive integer", "'abc'"),
    (DDPG, {"real_samples": 0}, "real_samples"),
    (DDPG, {"batch_size": 2.5}, "batch_size", "got 2.5"),
    (DDPG, {"gamma": 1.5}, "gamma", "(0, 1]"),
    (DDPG, {"tau": 0}, "tau"),
    (DDPG, {"hidden": [0, 8]}, "hidden[0]"),
    (DDPG, {"hidden": "wide"}, "hidden"),
    (DDPG, {"her_strategy": "random"}, "her_strategy", "'future'"),
    (DDPG, {"her_k": -1}, "her_k"),
    (DDPG, {"random_action_prob": 2}, "random_action_prob", "[0, 1]"),
    (DDPG, {"offline": "yes"}, "offline", "true or false"),
    (DDPG, {"seed": 1.5}, "seed"),
    (DDPG, {"realsamples": 5}, "realsamples", "unknown setting"),
    (BC, {"epochs": "3"}, "epochs", "'3'"),
    (BC, {"epochs": True}, "epochs", "got True"),
    (BC, {"lr": -1}, "lr", "positive number"),
    (BC, {"std": 0}, "std"),
    (BC, {"seed": -1}, "seed"),
    (BC, {"device": "tpu"}, "device"),
    (BC, {"val_fraction": ".5"}, "val_fraction"),
    (PPO, {"gamma": 0}, "gamma"),
    (PPO, {"gae_lambda": 2}, "gae_lambda"),
    (PPO, {"target_kl": -1}, "target_kl"),
    (PPO, {"max_steps": 0}, "max_steps"),
    (PPO, {"hidden": [64, "x"]}, "hidden[1]"),
    (PPO, {"clip": None}, "clip"),
    (PPO, {"steps": 1e400}, "steps"),
    (PPO, {"num_envs": [16]}, "num_envs"),
    (GAN, {"val_fraction": 0}, "val_fraction", "(0, 1)"),
    (GAN, {"precision": "fp16"}, "precision"),
    (GAN, {"extra": [1]}, "extra", "mapping"),
    (A2C, {"epsilon_finals": [2.0]}, "epsilon_finals[0]"),
    (A2C, {"q_loss": "l1"}, "q_loss"),
    (A2C, {"env_options": "grid"}, "env_options"),
]


@pytest.mark.parametrize("case", CONFIG_CASES, ids=lambda case: f"{case[0][1]}-{next(iter(case[1]))}")
def test_a_wrong_value_in_a_config_file_is_one_line_naming_the_file_and_the_key(
        case: tuple, capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    args, settings, *words = case
    (tmp_path / "data").mkdir()
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(settings))
    code, _, err = run(capsys, *_args(args, tmp_path), "--config", str(config))
    assert_one_line_error(code, err, "config.yaml", *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.yaml", "data"]


@pytest.mark.parametrize("text,words", [
    ("- 1\n- 2\n", ("YAML mapping",)),
    ("steps: [\n", ("unreadable config",)),
    ("!!python/object:os.system {}\n", ("unreadable config",)),  # safe_load: no tags that build objects
    ("\xff\xfe", ("unreadable config",)),
])
def test_a_config_file_that_is_not_a_mapping_of_settings_is_one_line(text: str, words: tuple,
                                                                     capsys: pytest.CaptureFixture,
                                                                     tmp_path: Path) -> None:
    config = tmp_path / "config.yaml"
    config.write_bytes(text.encode("latin-1"))
    code, _, err = run(capsys, *_args(PPO, tmp_path), "--config", str(config))
    assert_one_line_error(code, err, "config.yaml", *words)
    assert not (tmp_path / "out").exists()


def test_a_flag_overrides_a_bad_value_of_the_file_only_after_the_file_is_checked(capsys: pytest.CaptureFixture,
                                                                                 tmp_path: Path) -> None:
    config = tmp_path / "config.yaml"
    config.write_text("steps: -1\n")
    code, _, err = run(capsys, *_args(PPO, tmp_path), "--config", str(config), "--steps", "10")
    assert_one_line_error(code, err, "config.yaml", "steps")


# --- scenario files ----------------------------------------------------------------------------------------

F16 = {"name": "F-16", "side": "blue", "platform": "F-16", "intelligent": True,
       "behaviour": "mghdata.tactical.behaviours:F16Rules", "start": {"x": 0, "y": 0, "alt": 8000, "speed": 280}}
MIG = {"name": "MiG", "side": "red", "platform": "MiG-29", "behaviour": "mghdata.tactical.behaviours:EnemyFighterRules",
       "start": {"x": 0, "y": 50000, "alt": 8000, "heading_deg": 180}}


def _with(entity: dict, **changes: Any) -> dict:
    return {**entity, **changes}


SCENARIO_CASES = [
    ({"based_on": "a2g-3v2", "max_steps": -5}, "max_steps", "positive integer"),
    ({"based_on": "a2g-3v2", "max_steps": 2.5}, "max_steps"),
    ({"based_on": "a2a-3v3", "randomise": {"position_m": -1}}, "randomise.position_m"),
    ({"based_on": "a2a-3v3", "randomise": {"position": 100}}, "randomise", "unknown key position"),
    ({"based_on": "a2a-3v3", "max_step": 10}, "unknown key max_step"),
    ({"based_on": "a2a-3v3", "remove": "F-22"}, "remove"),
    ({"based_on": 5}, "based_on"),
    ({"based_on": "nowhere.yaml"}, "nowhere.yaml", "not found"),
    ({"entities": "F-16"}, "entities"),
    ({"entities": [F16, MIG, 5]}, "entities[2]", "mapping"),
    ({"entities": [_with(F16, start={"x": 0, "alt": -100}), MIG]}, "F-16.start.alt", "non-negative"),
    ({"entities": [_with(F16, start={"x": "far"}), MIG]}, "F-16.start.x", "'far'"),
    ({"entities": [_with(F16, start={"heading": 90}), MIG]}, "F-16.start", "unknown key heading"),
    ({"entities": [_with(F16, side="green"), MIG]}, "F-16.side", "'blue'"),
    ({"entities": [_with(F16, name=None), MIG]}, "entities[0].name"),
    ({"entities": [{k: v for k, v in F16.items() if k != "platform"}, MIG]}, "F-16", "missing key platform"),
    ({"entities": [_with(F16, intelligent="yes"), MIG]}, "F-16.intelligent", "true or false"),
    ({"entities": [_with(F16, route=[[0, 1]]), MIG]}, "F-16.route[0]", "3 values"),
    ({"entities": [_with(F16, behaviour={"name": "x:Y", "params": [1]}), MIG]}, "F-16.behaviour"),
    ({"entities": [_with(F16, behaviour="os.system"), MIG]}, "F-16.behaviour", "package.module:Class"),
    ({"entities": [_with(F16, overrides={"chaff": -3}), MIG]}, "F-16.overrides.chaff", "non-negative integer"),
    ({"entities": [_with(F16, overrides={"radar_weapon": {"type": "AIM-120", "rounds": -1}}), MIG]},
     "F-16.overrides.radar_weapon.rounds"),
    ({"entities": [_with(F16, overrides={"radar_weapon": {"type": "AIM-999"}}), MIG]}, "unknown weapon 'AIM-999'"),
    ({"entities": [_with(F16, overrides={"radar": {"pd": 1.5}}), MIG]}, "F-16.overrides.radar.pd", "[0, 1]"),
    ({"entities": [_with(F16, overrides={"speed_m_s": [400, 150]}), MIG]}, "F-16.overrides", "lowest, highest"),
    ({"entities": [_with(F16, overrides={"wings": 2}), MIG]}, "F-16.overrides", "unknown key wings"),
    ({"entities": [_with(F16, platform="Zeppelin"), MIG]}, "F-16.platform", "Zeppelin"),
    ({"entities": [F16, MIG], "weapons": {"X": {"guidance": "radar", "max_range_m": 1000,
                                                "pk": [0.5] * 4, "damage": [1, 0, 0]}}}, "weapons.X.pk", "5 values"),
    ({"entities": [F16, MIG], "weapons": {"X": {"guidance": "radar", "max_range_m": 1000,
                                                "pk": [1.5] * 5, "damage": [1, 0, 0]}}}, "weapons.X.pk[0]"),
    ({"entities": [F16, MIG], "weapons": {"X": {"guidance": "laser", "max_range_m": 1000,
                                                "pk": [0.5] * 5, "damage": [1, 0, 0]}}}, "weapons.X.guidance"),
    ({"entities": [F16, MIG], "weapons": {"X": {"guidance": "ir", "max_range_m": 0,
                                                "pk": [0.5] * 5, "damage": [1, 0, 0]}}}, "weapons.X.max_range_m"),
    ({"entities": [F16, MIG], "weapons": {"X": {"guidance": "ir", "max_range_m": 10,
                                                "pk": [0.5] * 5, "damage": [0.5, 0, 0]}}}, "weapons.X.damage", "sum"),
    ({"entities": [F16, MIG], "platforms": {"F-16": {"kind": "air", "chaff": -1}}}, "platforms.F-16.chaff"),
    ({"entities": [F16, MIG], "platforms": {"Z": "a tank"}}, "platforms.Z", "mapping"),
    ({"entities": [F16, _with(MIG, side="blue")]}, "both sides"),
    ({"entities": [_with(F16, intelligent=False), MIG]}, "intelligent: true"),
    ({"entities": [F16, _with(MIG, name="F-16")]}, "unique"),
    ({"entities": []}, "no entities"),
]


@pytest.mark.parametrize("case", SCENARIO_CASES, ids=lambda case: str(case[1]))
def test_a_bad_scenario_file_is_one_line_naming_the_file_and_the_key(case: tuple, capsys: pytest.CaptureFixture,
                                                                     tmp_path: Path) -> None:
    scenario, *words = case
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(scenario))
    before = path.read_bytes()
    code, _, err = run(capsys, "record", "--source", "tactical", "--scenario", str(path), "--episodes", "1",
                       "-o", str(tmp_path / "out.mcap"))
    assert_one_line_error(code, err, "mine.yaml", *words)
    assert path.read_bytes() == before and not (tmp_path / "out.mcap").exists()


def test_every_problem_of_a_scenario_is_named_at_once() -> None:
    from mghdata.tactical.scenario import scenario_from_dict

    with pytest.raises(BadInputError) as err:
        scenario_from_dict({"max_steps": 0, "entities": [_with(F16, start={"alt": -1}), _with(MIG, side="x")]})
    message = str(err.value)
    assert "max_steps" in message and "F-16.start.alt" in message and "MiG.side" in message
    assert "\n" not in message


def test_the_built_in_scenarios_and_the_catalogue_meet_the_schema() -> None:
    from mghdata.tactical.scenario import builtin_scenarios, load_scenario

    for name in builtin_scenarios():
        scenario = load_scenario(name)
        assert scenario.max_steps == 250 and len(scenario.intelligent) >= 1


def test_a_valid_custom_scenario_loads_with_the_schemas_defaults(tmp_path: Path) -> None:
    from mghdata.tactical.scenario import load_scenario

    path = tmp_path / "duel.yaml"
    path.write_text(yaml.safe_dump({"name": "duel", "entities": [F16, MIG]}))
    scenario = load_scenario(path)
    assert scenario.name == "duel" and scenario.max_steps == 250
    assert scenario.entities[1].start.speed == scenario.entities[1].platform.cruise_m_s  # speed: cruise by default


# --- the validator -----------------------------------------------------------------------------------------

class Colour(StrEnum):
    red = "red"
    blue = "blue"


@dataclass(frozen=True)
class Inner:
    size: PositiveInt
    name: str = "x"


@dataclass(frozen=True)
class Settings:
    steps: PositiveInt = 3
    """Updates."""
    rate: PositiveFloat = 0.5
    p: Probability = 0.1
    hidden: tuple[PositiveInt, ...] = (8,)
    pair: tuple[float, float] = (0.0, 1.0)
    mode: Literal["a", "b"] = "a"
    colour: Colour = Colour.red
    cap: PositiveInt | None = None
    inner: Inner | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_config(self)


@pytest.mark.parametrize("kind,value,expected", [
    (PositiveInt, 3, 3),
    (PositiveFloat, 2, 2.0),
    (Probability, 1, 1.0),
    (Discount, 1, 1.0),
    (Seed, 2**32 - 1, 2**32 - 1),
    (tuple[PositiveInt, ...], [1, 2], (1, 2)),
    (tuple[float, float], (1, 2), (1.0, 2.0)),
    (list[str], ("a",), ["a"]),
    (Literal["a", "b"], "b", "b"),
    (Colour, "blue", Colour.blue),
    (PositiveInt | None, None, None),
    (str | Inner, {"size": 2}, Inner(2)),
    (dict[str, int], {"a": 1}, {"a": 1}),
    (Any, object, object),
    (Annotated[int | None, NON_NEGATIVE], 0, 0),
])
def test_the_validator_accepts_what_a_field_declares(kind: Any, value: Any, expected: Any) -> None:
    got = check(kind, value, "x")
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize("kind,value,message", [
    (PositiveInt, 0, "x: expected a positive integer, got 0"),
    (PositiveInt, "abc", "x: expected a positive integer, got 'abc'"),
    (PositiveInt, 2.0, "got 2.0"),  # a float where an int is due: never rounded
    (PositiveInt, True, "got True"),  # a bool is no number
    (PositiveFloat, float("nan"), "expected a positive number, got nan"),
    (PositiveFloat, 10**400, "expected a positive number"),
    (float, "1.5", "expected a number, got '1.5'"),
    (Probability, -0.1, "a number in [0, 1]"),
    (Discount, 0, "a number in (0, 1]"),
    (Annotated[float, Bounds(0, 1, high_open=True)], 1, "a number in [0, 1)"),
    (Annotated[int, Bounds(8)], 4, "an integer >= 8"),
    (Annotated[float, Bounds(high=2)], 3, "a number <= 2"),
    (Seed, -1, "an integer in [0, 4294967295]"),
    (bool, 1, "true or false"),
    (str, 5, "a string"),
    (Literal["a", "b"], "c", "one of 'a', 'b'"),
    (Literal[1, 2], True, "one of 1, 2"),
    (Colour, "green", "one of 'red', 'blue'"),
    (tuple[float, float], [1], "a list of 2 values, each a number"),
    (tuple[PositiveInt, ...], [1, 0], "x[1]: expected a positive integer"),
    (tuple[int, ...], "12", "a list"),
    (dict[str, int], [1], "a mapping"),
    (dict[str, int], {"a": "b"}, "x.a: expected an integer"),
    (PositiveInt | None, -1, "expected a positive integer, got -1"),
    (str | Inner, {"size": 0}, "x.size: expected a positive integer"),
    (str | Inner, 5, "a string or a mapping"),
    (Inner, {"size": 1, "colour": 2}, "x: unknown key colour"),
    (Inner, {}, "x: missing key size"),
])
def test_the_validator_refuses_in_one_line_naming_where_and_what(kind: Any, value: Any, message: str) -> None:
    with pytest.raises(BadArgumentError) as err:
        check(kind, value, "x")
    assert message in str(err.value) and "\n" not in str(err.value) and len(str(err.value)) < 200


def test_check_fields_refuses_unknown_and_missing_keys_or_collects_every_problem() -> None:
    assert check_fields(Settings, {"steps": 5, "hidden": [4]}, "f.yaml: ", partial=True) == {"steps": 5,
                                                                                          "hidden": (4,)}
    with pytest.raises(BadArgumentError, match=r"^f.yaml: unknown keys lr, stpes \(known: steps, rate"):
        check_fields(Settings, {"stpes": 5, "lr": 1}, "f.yaml: ")
    with pytest.raises(BadArgumentError, match=r"^f.yaml: steps: expected a positive integer, got 0$"):
        check_fields(Settings, {"steps": 0}, "f.yaml: ")
    with pytest.raises(BadArgumentError, match="^missing key size$"):
        check_fields(Inner, {})
    with pytest.raises(BadArgumentError, match="expected a mapping"):
        check_fields(Inner, [1, 2], "f.yaml: ")
    problems: list[str] = []
    assert check_fields(Settings, {"steps": 0, "rate": 1, "p": 2, "nope\n": 1}, problems=problems) == {"rate": 1.0}
    assert len(problems) == 3 and all("\n" not in p for p in problems)  # a key with a newline is shown repr'd


def test_check_config_holds_a_config_built_in_code_to_its_fields_and_normalises_it() -> None:
    s = Settings(rate=1, hidden=[2, 3], inner={"size": 4}, colour="blue")
    assert s.rate == 1.0 and type(s.rate) is float and s.hidden == (2, 3) and s.inner == Inner(4)
    assert s.colour is Colour.blue
    with pytest.raises(BadArgumentError, match=r"^--steps: expected a positive integer, got -1$"):
        Settings(steps=-1)
    with pytest.raises(BadArgumentError, match="--cap"):
        Settings(cap=0)


def test_describe_and_constrained_read_the_declarations() -> None:
    assert describe(PositiveInt | None) == "a positive integer"
    assert describe(Annotated[int | None, NON_NEGATIVE]) == "a non-negative integer"
    assert describe(tuple[PositiveInt, ...]) == "a list (a positive integer each)"
    assert constrained(PositiveInt) and constrained(Literal["a"]) and constrained(PositiveFloat | None)
    assert not constrained(int) and not constrained(str | None) and not constrained(tuple[int, ...])


def test_check_fits_says_the_limit() -> None:
    check_fits(1024, "a small image")
    with pytest.raises(BadArgumentError, match=r"^huge needs .* GiB for one image; this machine allows .* GiB"):
        check_fits(machine_memory(), "huge")


def test_the_stage_configs_declare_a_bound_for_every_count_and_rate() -> None:
    """Every int or float field of a stage's config is bounded (or a choice), so no stage checks its own."""
    import typing

    from eval.homography import HomographyConfig
    from train.bc import BCConfig
    from train.discrete import RLConfig
    from train.gan import GanConfig
    from train.mgh import MghConfig
    from train.ppo import PPOConfig

    for cls in (BCConfig, RLConfig, GanConfig, MghConfig, PPOConfig, HomographyConfig):
        for name, kind in typing.get_type_hints(cls, include_extras=True).items():
            if typing.get_type_hints(cls)[name] in (int, float, int | None, float | None):
                assert constrained(kind), f"{cls.__name__}.{name} has no bounds"


def test_checked_holds_a_commands_options_to_their_bounds_and_names_them() -> None:
    from typer.testing import CliRunner

    from mghdata.cli.options import checked

    app = typer.Typer()

    @app.command()
    @checked("eval.homography:HomographyConfig")
    def command(count: Annotated[int, typer.Option("--how-many", help="n"), Bounds(1)] = 1,
                tau: Annotated[float, typer.Option(help="t")] = 3.0,
                free: Annotated[int, typer.Option(help="f")] = 0) -> None:
        typer.echo(f"{count} {tau} {free}")

    runner = CliRunner()
    assert runner.invoke(app, ["--how-many", "2", "--free", "-5"]).output.strip() == "2 3.0 -5"
    for args, message in ((["--how-many", "0"], "--how-many: expected a positive integer, got 0"),
                          (["--tau", "-1"], "--tau: expected a positive number, got -1.0")):
        result = runner.invoke(app, args)
        assert isinstance(result.exception, BadArgumentError) and str(result.exception) == message
