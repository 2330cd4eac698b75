"""The ``mghdata`` command: thin sub-commands over library functions.

User errors (:class:`~mghdata.errors.MghdataError`) print one line and exit 1;
Ctrl-C exits 130 after the command has closed its files; bugs keep their traceback.
"""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import click
import typer

from mghdata.errors import BadArgumentError, MghdataError

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode="markdown",
                  help="Offline-data-first toolkit for drone RL: record flights to MCAP, convert to LeRobot, "
                       "and work with the datasets.\n\nExample: `mghdata demo`")
dataset_app = typer.Typer(no_args_is_help=True, help="Operations on LeRobot datasets and MCAP flight logs.")
app.add_typer(dataset_app, name="dataset")
train_app = typer.Typer(no_args_is_help=True, help="Train stages; each writes a run folder.")
app.add_typer(train_app, name="train")
eval_app = typer.Typer(no_args_is_help=True, help="Evaluations; each writes report.html, metrics.json and PNGs.")
app.add_typer(eval_app, name="eval")
sim_app = typer.Typer(no_args_is_help=True, help="Run a simulator directly and watch it.")
app.add_typer(sim_app, name="sim")
emulate_app = typer.Typer(no_args_is_help=True, help="A real vehicle's wire protocol on this machine, flown by the "
                                                     "simulator.")
app.add_typer(emulate_app, name="emulate")

Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")]
Output = Annotated[Path, typer.Option("-o", "--output", help="Output path.")]


class Source(StrEnum):
    sim = "sim"
    coverage = "coverage"
    tactical = "tactical"
    tello = "tello"
    mavlink = "mavlink"


class Format(StrEnum):
    lerobot = "lerobot"
    mcap = "mcap"


def _camera_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadArgumentError(f"--camera-size must look like 320x240, got {text!r}") from None
    if w < 8 or h < 8:
        raise BadArgumentError(f"--camera-size {text} is too small (minimum 8x8)")
    return w, h


def _int_list(text: str | None, option: str) -> list[int] | None:
    """``"2000,5000"`` -> ``[2000, 5000]``; a user error names the option."""
    if text is None:
        return None
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadArgumentError(f"{option} must be a comma-separated list of integers, got {text!r}") from None


def _print(summary: dict) -> None:
    typer.echo(json.dumps(summary, indent=2, default=str))


@app.command()
def record(
    ctx: typer.Context,
    output: Output,
    source: Annotated[Source, typer.Option(help="What flies: sim (the QuadRoom quadcopter), coverage (UAV "
                                                "base stations), tactical (the air-combat CGF "
                                                "simulator), tello (a Tello / RoboMaster TT over "
                                                "its SDK) or mavlink (an ArduPilot / PX4 autopilot); "
                                                "the real ones behind the safety guard.")] = Source.sim,
    pilot: Annotated[str, typer.Option(help="sim: expert (scripted, human-like), random, keyboard or policy:RUN "
                                            "(a `train ddpg` run); coverage: policy:RUN, greedy, random or "
                                            "static; tactical: rules (= expert, the rule-based F-16s), "
                                            "random or policy:RUN (a `train bc`/`train ppo` run).")] = "expert",
    samples: Annotated[int | None, typer.Option(help="Stop after this many control steps (finishing the "
                                                     "episode).")] = None,
    episodes: Annotated[int | None, typer.Option(help="Stop after this many episodes.")] = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds of flight.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed: the same seed flies the same flights.")] = None,
    max_steps: Annotated[int, typer.Option(help="Episode time limit in control steps (0.2 s each); tactical: "
                                                "1 s steps, default the scenario's (250).")] = 100,
    camera_size: Annotated[str, typer.Option(help="Simulated camera resolution WxH (the Tello's is "
                                                  "960x720).")] = "320x240",
    camera_fps: Annotated[float, typer.Option(help="Simulated camera rate; a multiple of the 5 Hz "
                                                   "control rate.")] = 15.0,
    wind: Annotated[float, typer.Option(help="Mean wind speed in m/s (simulator).")] = 0.0,
    gust: Annotated[float, typer.Option(help="Wind gust standard deviation in m/s (simulator).")] = 0.0,
    test_trace: Annotated[bool, typer.Option("--test-trace", help="coverage: fly the fixed test user trace "
                                                                  "of `eval coverage`.")] = False,
    scenario: Annotated[str, typer.Option(help="tactical: a built-in scenario (a2a-3v3, a2g-3v3, a2g-3v2) or a "
                                               "scenario YAML file.")] = "a2a-3v3",
    random_starts: Annotated[bool, typer.Option("--random-starts", help="tactical: randomise every episode's "
                                                                        "start (the scenario's randomise: "
                                                                        "block).")] = False,
    num_envs: Annotated[int, typer.Option(help="tactical: episodes flown at once (vectorised).")] = 16,
    image_every: Annotated[int, typer.Option(help="tactical: a top-down picture every N steps on "
                                                  "/tactical/image (0: none, ~5x faster).")] = 1,
    tello_host: Annotated[str, typer.Option(help="tello: the drone's address (`mghdata emulate tello`: "
                                                 "127.0.0.1).")] = "192.168.10.1",
    mavlink_url: Annotated[str, typer.Option(help="mavlink: a pymavlink connection string (ArduPilot SITL and "
                                                  "`mghdata emulate mavlink`: tcp:127.0.0.1:5760; PX4 SITL: "
                                                  "udpin:0.0.0.0:14540).")] = "tcp:127.0.0.1:5760",
    camera: Annotated[str, typer.Option(help="mavlink: render (the QuadRoom camera from the reported pose, at "
                                             "--camera-size), none, or a video stream's URL (rtsp://..., "
                                             "udp://@:5600, a file), resized to --camera-size.")] = "render",
    overwrite: Overwrite = False,
) -> None:
    """Fly episodes and record them to an MCAP flight log (viewable in Foxglove).

    Examples:

    `mghdata record --source sim --pilot expert --samples 10000 --seed 1 -o flights/room.mcap`

    `mghdata record --source sim --pilot policy:runs/mgh-10k --episodes 20 -o flights/mgh-eval.mcap`

    `mghdata record --source tello --pilot keyboard --episodes 3 -o flights/tello.mcap`

    `mghdata record --source mavlink --mavlink-url tcp:127.0.0.1:5760 --pilot random --duration 30 -o
    flights/sitl.mcap`

    `mghdata record --source coverage --pilot policy:runs/adqn-cov --episodes 3 -o flights/cov.mcap`

    `mghdata record --source tactical --scenario a2g-3v2 --pilot rules --episodes 200 --random-starts -o
    flights/cgf-a2g.mcap`

    `mghdata record --source tactical --scenario a2g-3v2 --pilot policy:runs/ppo-a2g-bc --episodes 20 -o
    flights/ppo.mcap`
    """
    if source == Source.coverage:
        _record_coverage(output, pilot, episodes or 1, seed, test_trace, overwrite)
        return
    if source == Source.tactical:
        if samples is not None or duration is not None:
            raise BadArgumentError("--source tactical records whole episodes: give --episodes")
        given = ctx.get_parameter_source("max_steps")   # the default (100) is the quadcopter's, not a scenario's
        _record_tactical(output, pilot, 1 if episodes is None else episodes, seed, scenario, random_starts,
                         num_envs, None if given is not None and given.name == "DEFAULT" else max_steps, image_every,
                         overwrite)
        return
    from dataclasses import replace

    from mghdata.outputs import check_output, remove_path
    from mghdata.quadroom.quad import QuadSpec
    from mghdata.quadroom.room import CameraSpec
    from mghdata.recorder import RecordBudget
    from mghdata.recorder import record as run_record
    from mghdata.vehicles.sim import SimConfig, SimQuad

    budget = RecordBudget(samples=samples, episodes=episodes, duration=duration, max_steps=max_steps)
    width, height = _camera_size(camera_size)
    try:
        config = SimConfig(quad=replace(QuadSpec(), wind_speed=wind, wind_gust=gust),
                           camera=CameraSpec(width, height), camera_fps=camera_fps,
                           realtime=pilot == "keyboard")  # a person flies at the speed of the clock
    except ValueError as exc:
        raise BadArgumentError(str(exc)) from None
    from train.pilots import quad_pilot

    flyer = quad_pilot(pilot)
    remove_path(check_output(output, overwrite))
    if source == Source.tello:
        from mghdata.vehicles.guard import guarded
        from mghdata.vehicles.tello import TelloConfig, TelloVehicle

        vehicle = guarded(TelloVehicle(TelloConfig(host=tello_host)))
    elif source == Source.mavlink:
        from mghdata.vehicles.guard import guarded
        from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle

        vehicle = guarded(MavlinkVehicle(MavlinkConfig(url=mavlink_url, camera=camera,
                                                       camera_size=(width, height))))
    else:
        vehicle = SimQuad(config)
    with vehicle:  # a Tello or an autopilot lands and lets go of its link whatever happens
        summary = run_record(vehicle, flyer, output, budget, seed=seed, source=source.value)
    line = (f"{summary.episodes} episodes, {summary.samples} samples, success rate {summary.success_rate:.0%} "
            f"-> {summary.path}")
    if summary.interrupted:
        typer.echo(f"interrupted: {line} (closed cleanly)", err=True)
        raise typer.Exit(130)
    typer.echo(line)


@emulate_app.command("tello")
def emulate_tello(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="SDK command port.")] = 8889,
    loss: Annotated[float, typer.Option(help="Probability of dropping each datagram.")] = 0.0,
    latency: Annotated[float, typer.Option(help="Seconds of delay on everything sent.")] = 0.0,
    drop_after: Annotated[float | None, typer.Option(help="Go silent after this many seconds (a lost "
                                                          "link).")] = None,
    video_stall_after: Annotated[float | None, typer.Option(help="Stop sending video after this many seconds "
                                                                 "(state and replies go on).")] = None,
    video_stall_for: Annotated[float | None, typer.Option(help="How long the video stall lasts (default: for "
                                                               "good).")] = None,
    camera_size: Annotated[str, typer.Option(help="Video resolution WxH.")] = "960x720",
) -> None:
    """A Tello on this machine until Ctrl-C: SDK commands, 10 Hz state to port 8890, H.264 to port 11111.

    Example: `mghdata emulate tello`, then in another terminal `mghdata record --source tello --tello-host
    127.0.0.1 --pilot random --duration 20 -o flights/emulated.mcap`
    """
    import time

    from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig

    if not 0 <= loss < 1 or latency < 0:
        raise BadArgumentError(f"--loss must be in [0, 1) and --latency at least 0, got {loss} and {latency}")
    if video_stall_for is not None and (video_stall_after is None or video_stall_for <= 0):
        raise BadArgumentError("--video-stall-for needs --video-stall-after and must be more than 0")
    config = TelloEmulatorConfig(host=host, command_port=port, camera_size=_camera_size(camera_size), loss=loss,
                                 latency_s=latency, drop_after_s=drop_after, video_stall_after_s=video_stall_after,
                                 video_stall_for_s=video_stall_for)
    with TelloEmulator(config):
        typer.echo(f"Tello emulator on {host}:{port} (state -> port {config.state_port}, video -> port "
                   f"{config.video_port}); Ctrl-C stops it")
        while True:
            time.sleep(1)


@emulate_app.command("mavlink")
def emulate_mavlink(
    url: Annotated[str, typer.Option(help="Where to serve: tcp:HOST:PORT.")] = "tcp:127.0.0.1:5760",
    arm_ready: Annotated[float, typer.Option(help="Seconds after start before arming is accepted (SITL: "
                                                  "~40).")] = 0.0,
    origin_delay: Annotated[float, typer.Option(help="Seconds after start before the local position and GUIDED "
                                                     "(SITL: ~18).")] = 0.0,
    drop_after: Annotated[float | None, typer.Option(help="Go silent after this many seconds (a lost "
                                                          "link).")] = None,
    autopilot: Annotated[str, typer.Option(help="ardupilot (ArduCopter: GUIDED, NAV_TAKEOFF) or px4 (OFFBOARD, "
                                                "PX4 modes).")] = "ardupilot",
) -> None:
    """An ArduCopter (or a PX4) on this machine until Ctrl-C: MAVLink 2 over TCP, flown by the QuadRoom physics.

    Example: `mghdata emulate mavlink`, then in another terminal `mghdata record --source mavlink --pilot random
    --duration 20 -o flights/emulated.mcap` (or `mavproxy.py --master tcp:127.0.0.1:5760`)
    """
    import time

    from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig

    kind, _, address = url.partition(":")
    host, _, port = address.rpartition(":")
    if kind != "tcp" or not host or not port.isdigit():
        raise BadArgumentError(f"--url must look like tcp:127.0.0.1:5760, got {url!r}")
    if arm_ready < 0 or origin_delay < 0:
        raise BadArgumentError(f"--arm-ready and --origin-delay must be at least 0, got {arm_ready} and "
                               f"{origin_delay}")
    config = MavlinkEmulatorConfig(host=host, port=int(port), arm_ready_s=arm_ready, origin_s=origin_delay,
                                   drop_after_s=drop_after, autopilot=autopilot)
    with MavlinkEmulator(config) as emulator:
        name = "PX4" if autopilot == "px4" else "ArduCopter"
        typer.echo(f"MAVLink emulator ({name}, system 1) on {emulator.url}; Ctrl-C stops it")
        while True:
            time.sleep(1)

def _record_coverage(output: Path, pilot: str, episodes: int, seed: int | None, test_trace: bool,
                     overwrite: bool) -> None:
    from mghdata.coverage.env import CoverageEnv
    from mghdata.coverage.log import record_coverage
    from mghdata.outputs import check_output, remove_path
    from train.discrete import TEST_TRACE_SEED
    from train.pilots import coverage_pilot

    act, settings = coverage_pilot(pilot, seed)
    env = CoverageEnv(fixed_trace_seed=TEST_TRACE_SEED if test_trace else None, **settings)
    remove_path(check_output(output, overwrite))
    rec = record_coverage(env, act, output, episodes, seed=seed, pilot_name=pilot)
    line = f"{rec.episodes} episodes, {rec.steps} steps, mean SINR {rec.mean_sinr_db:.2f} dB -> {rec.path}"
    if rec.interrupted:
        typer.echo(f"interrupted: {line} (closed cleanly)", err=True)
        raise typer.Exit(130)
    typer.echo(line)


def _record_tactical(output: Path, pilot: str, episodes: int, seed: int | None, scenario: str, random_starts: bool,
                     num_envs: int, max_steps: int | None, image_every: int, overwrite: bool) -> None:
    from mghdata.outputs import check_output, remove_path
    from mghdata.tactical.log import make_env, record_tactical
    from train.pilots import tactical_pilot

    make_env(scenario, 1, random_starts, max_steps)  # a bad scenario or argument fails before any file is touched
    flyer = tactical_pilot(pilot, seed)
    if episodes < 1:
        raise BadArgumentError(f"--episodes must be at least 1, got {episodes}")
    if num_envs < 1:
        raise BadArgumentError(f"--num-envs must be at least 1, got {num_envs}")
    remove_path(check_output(output, overwrite))
    rec = record_tactical(scenario, output, episodes, flyer, seed=seed, random_start=random_starts,
                          num_envs=num_envs, max_steps=max_steps, image_every=image_every,
                          pilot_name={"expert": "rules"}.get(pilot, pilot))
    outcomes = ", ".join(f"{k} {v}" for k, v in sorted(rec.outcomes.items()))
    line = (f"{rec.episodes} episodes ({outcomes}), {rec.samples} samples in {rec.wall_s:.1f} s "
            f"({rec.samples_per_s:,.0f} samples/s) -> {rec.path}")
    if rec.interrupted:
        typer.echo(f"interrupted: {line} (closed cleanly)", err=True)
        raise typer.Exit(130)
    typer.echo(line)


@sim_app.command("tactical")
def sim_tactical(
    scenario: Annotated[str, typer.Option(help="A built-in scenario (a2a-3v3, a2g-3v3, a2g-3v2) or a scenario "
                                               "YAML file.")] = "a2a-3v3",
    pilot: Annotated[str, typer.Option(help="Who flies the agents: rules (the rule-based F-16s), random or "
                                            "policy:RUN (a `train bc`/`train ppo` run).")] = "rules",
    seed: Annotated[int | None, typer.Option(help="Seed: the same seed flies the same episode.")] = None,
    random_start: Annotated[bool, typer.Option("--random-start", help="Randomise the start.")] = False,
    max_steps: Annotated[int | None, typer.Option(help="Episode horizon in 1 s steps [default: the "
                                                       "scenario's, 250].")] = None,
    render: Annotated[Path | None, typer.Option(help="Write a self-contained HTML replay (animated top-down "
                                                     "view, event list) here.")] = None,
    from_log: Annotated[Path | None, typer.Option(help="Replay an episode of this tactical log instead of "
                                                       "flying one.")] = None,
    episode: Annotated[int, typer.Option(help="With --from-log: which episode.")] = 0,
    size: Annotated[int, typer.Option(help="Replay picture size in pixels.")] = 480,
    overwrite: Overwrite = False,
) -> None:
    """Fly one tactical engagement (or take one from a log), print its outcome, and render a replay.

    Examples:

    `mghdata sim tactical --scenario a2a-3v3 --seed 1 --pilot rules --render replay.html`

    `mghdata sim tactical --from-log flights/cgf-a2g.mcap --episode 3 --render replay.html`
    """
    from mghdata.outputs import check_output
    from mghdata.tactical.replay import from_log as load_engagement
    from mghdata.tactical.replay import simulate, write_replay

    if render is not None:
        check_output(render, overwrite)
    from train.pilots import tactical_pilot

    engagement = load_engagement(from_log, episode) if from_log is not None else \
        simulate(scenario, tactical_pilot(pilot, seed), seed, random_start, max_steps,
                 pilot_name={"expert": "rules"}.get(pilot, pilot))
    summary = engagement.summary()
    typer.echo(", ".join(f"{k}: {v}" for k, v in summary.items() if v is not None))
    if render is not None:
        typer.echo(f"replay -> {write_replay(engagement, render, size=size, overwrite=overwrite)}")


@app.command()
def info(path: Annotated[Path, typer.Argument(help="An MCAP file or a LeRobot dataset folder.")],
         as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """Summarise a flight log or a dataset: episodes, samples, duration, success rate, topics.

    Example: `mghdata info flights/room.mcap`
    """
    from dataset_tools.info import format_info
    from dataset_tools.info import info as run_info

    summary = run_info(path)
    typer.echo(json.dumps(summary, indent=2, default=str) if as_json else format_info(summary))


@app.command()
def convert(
    path: Annotated[Path, typer.Argument(help="An MCAP flight log, a LeRobot dataset folder, or a MAVLink "
                                              "telemetry log (.tlog).")],
    output: Output,
    to: Annotated[Format, typer.Option(help="Target format.")],
    image_size: Annotated[int, typer.Option(help="Training image size (square), MCAP -> LeRobot.")] = 64,
    episodes: Annotated[str | None, typer.Option(help="Only these episodes, e.g. 1,2 (LeRobot -> MCAP).")] = None,
    overwrite: Overwrite = False,
) -> None:
    """Convert a flight log to a LeRobot dataset, a LeRobot dataset (any) back to MCAP, or a MAVLink .tlog to MCAP.

    Examples:

    `mghdata convert flights/room.mcap --to lerobot --image-size 64 -o datasets/room`

    `mghdata convert datasets/room --to mcap -o back.mcap`

    `mghdata convert flight.tlog --to mcap -o flights/flight.mcap`
    """
    if path.suffix.lower() == ".tlog":
        from mghdata.log.tlog import import_tlog

        if to is not Format.mcap:
            raise BadArgumentError(f"{path}: a .tlog converts --to mcap")
        tlog = import_tlog(path, output, overwrite=overwrite)
        cut = ", ends mid-record" if tlog.truncated else ""
        typer.echo(f"{tlog.messages:,} MAVLink messages of {len(tlog.counts)} types, {tlog.poses:,} poses, "
                   f"{tlog.events} events, {tlog.duration_s:.0f} s; {tlog.skipped_bytes:,} bytes skipped{cut} "
                   f"-> {tlog.path}")
        return
    from mghdata.lerobot.bridge import lerobot_to_mcap, mcap_to_lerobot

    if to is Format.lerobot:
        if path.is_dir():
            raise BadArgumentError(f"{path}: is a folder; --to lerobot converts an MCAP flight log")
        summary = mcap_to_lerobot(path, output, image_size=image_size, overwrite=overwrite)
    else:
        if not path.is_dir():
            raise BadArgumentError(f"{path}: --to mcap converts a LeRobot dataset folder")
        summary = lerobot_to_mcap(path, output, episodes=_int_list(episodes, "--episodes"), overwrite=overwrite)
    typer.echo(f"{summary.episodes} episodes, {summary.frames} frames -> {summary.path}")


@app.command()
def target(output: Output, pixels: Annotated[int, typer.Option(help="Image side in pixels.")] = 2000,
           overwrite: Overwrite = False) -> None:
    """Write the printable target marker (ArUco 4x4_50, id 0) as a PNG.

    Print it so the black square is 0.8 m high (or set the room's target size to match).

    Example: `mghdata target -o target.png`
    """
    import cv2

    from mghdata.outputs import check_output
    from mghdata.quadroom.target import marker_image

    if pixels < 100:
        raise BadArgumentError("--pixels must be at least 100")
    check_output(output, overwrite)
    cv2.imwrite(str(output), cv2.cvtColor(marker_image(pixels), cv2.COLOR_RGB2BGR))
    typer.echo(f"target marker -> {output}")


@app.command()
def demo(
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the demo's files.")] = Path("demo"),
    samples: Annotated[int, typer.Option(help="Samples to record.")] = 2000,
    seed: Annotated[int, typer.Option(help="Seed of the flights.")] = 1,
    gan_epochs: Annotated[int, typer.Option(help="Epochs of world-model training.")] = 5,
    real_samples: Annotated[int, typer.Option(help="Real samples MGH flies while training.")] = 1000,
    overwrite: Overwrite = False,
) -> None:
    """The main job end to end on the simulator: record, convert, summarise, train the world model, score it,
    train MGH on the data and the model, fly the policy.

    Example: `mghdata demo -o demo --samples 2000`
    """
    from mghdata.cli.demo import run_demo

    for line in run_demo(output, samples=samples, seed=seed, overwrite=overwrite, gan_epochs=gan_epochs,
                         real_samples=real_samples):
        typer.echo(line)


@dataset_app.command("info")
def dataset_info(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP file.")]) -> None:
    """Same as `mghdata info`. Example: `mghdata dataset info datasets/room`"""
    info(path)


@dataset_app.command()
def validate(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP file.")]) -> None:
    """Structural checks; names each failure and exits 1 if any.

    Example: `mghdata dataset validate datasets/room`
    """
    from dataset_tools.validate import validate as run_validate

    problems = run_validate(path)
    for problem in problems:
        typer.echo(f"{path}: {problem}", err=True)
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{path}: valid")


@dataset_app.command()
def subsample(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
              samples: Annotated[int, typer.Option(help="Samples (transitions) to keep, by whole episodes.")],
              seed: Annotated[int, typer.Option(help="Seed of the episode draw.")] = 0,
              overwrite: Overwrite = False) -> None:
    """Keep about N samples in whole, randomly drawn episodes (never more than N).

    Example: `mghdata dataset subsample datasets/room --samples 2000 -o datasets/room-2k`
    """
    from dataset_tools.subsample import subsample as run

    _print(run(path, output, samples=samples, seed=seed, overwrite=overwrite))


@dataset_app.command()
def split(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder.")], output: Output,
          val: Annotated[float, typer.Option(help="Fraction of episodes for validation.")] = 0.2,
          seed: Annotated[int, typer.Option(help="Seed of the episode draw.")] = 0,
          overwrite: Overwrite = False) -> None:
    """Split by episode into OUTPUT/train and OUTPUT/val.

    Example: `mghdata dataset split datasets/room --val 0.2 -o datasets/room-split`
    """
    from dataset_tools.split import split as run

    _print(run(path, output, val_fraction=val, seed=seed, overwrite=overwrite))


@dataset_app.command()
def merge(paths: Annotated[list[Path], typer.Argument(help="Two or more LeRobot dataset folders.")], output: Output,
          overwrite: Overwrite = False) -> None:
    """Merge datasets with the same features.

    Example: `mghdata dataset merge datasets/a datasets/b -o datasets/ab`
    """
    from dataset_tools.merge import merge as run

    _print(run(paths, output, overwrite=overwrite))


@dataset_app.command()
def relabel(path: Annotated[Path, typer.Argument(help="A LeRobot dataset folder or an MCAP flight log.")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Recompute target labels and rewards with the ArUco detector.

    Example: `mghdata dataset relabel flights/room.mcap -o flights/room-relabelled.mcap`
    """
    from dataset_tools.relabel import relabel as run

    _print(run(path, output, overwrite=overwrite))


@dataset_app.command()
def recover(path: Annotated[Path, typer.Argument(help="An MCAP file cut short (e.g. by kill -9).")],
            output: Output, overwrite: Overwrite = False) -> None:
    """Salvage every complete chunk of a damaged recording into a valid MCAP.

    Example: `mghdata dataset recover flights/crashed.mcap -o flights/recovered.mcap`
    """
    from dataset_tools.recover import recover as run

    _print(run(path, output, overwrite=overwrite))


def _config_fields(cls: type, config: Path | None) -> dict:
    """The settings of the dataclass ``cls`` in a YAML file (``--config``); other keys are ignored, so a run's
    own ``config.yaml`` can be given back."""
    import yaml

    if config is None:
        return {}
    try:
        fields = yaml.safe_load(config.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise BadArgumentError(f"{config}: unreadable config ({exc.__class__.__name__})") from None
    if not isinstance(fields, dict):
        raise BadArgumentError(f"{config}: a config file must be a YAML mapping of settings")
    return {k: v for k, v in fields.items() if k in cls.__dataclass_fields__}


def _build_config(cls: type, config: Path | None, flags: dict, **fixed: object) -> object:
    """A config dataclass from a YAML file (``--config``), overridden by the flags given."""
    given = {k: v for k, v in flags.items() if v is not None}
    try:
        return cls(**{**_config_fields(cls, config), **given, **fixed})
    except TypeError as exc:
        raise BadArgumentError(f"bad config: {exc}") from None


@train_app.command("gan")
def train_gan(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset of QuadRoom transitions.")],
    output: Output,
    model: Annotated[str | None, typer.Option(help="gan (adversarial + regression; default) or mse "
                                                   "(regression only).")] = None,
    steps: Annotated[int | None, typer.Option(help="Epochs over the training transitions [default: 20].")] = None,
    batch_size: Annotated[int | None, typer.Option(help="Minibatch size [default: 64].")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of GanConfig fields; flags override it.")] = None,
    device: Annotated[str | None, typer.Option(help="auto, cpu or cuda [default: auto].")] = None,
    previous_action: Annotated[bool | None, typer.Option(
        "--previous-action/--no-previous-action",
        help="Condition on the action before a_t too (command latency); --no-previous-action "
             "gives the paper's inputs [default: yes].")] = None,
    overwrite: Overwrite = False,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in OUTPUT from its checkpoint.")] = False,
) -> None:
    """Fit the conditional-GAN world model (or the MSE baseline) on logged transitions.

    Example: `mghdata train gan --dataset datasets/room-8k -o runs/gan-8k`
    """
    from eval.world_model import score_run
    from train.gan import GanConfig, train

    flags = {"model": model, "epochs": steps, "batch_size": batch_size, "seed": seed, "device": device,
             "previous_action": previous_action}
    cfg = _build_config(GanConfig, config, flags, dataset=str(dataset), output=str(output))
    run = train(cfg, overwrite=overwrite, resume=resume)
    figures = score_run(run)
    h = figures["homography"]
    error = "n/a (no scorable pair)" if h["error_mean"] is None else f"{h['error_mean']:.3f} ± {h['error_std']:.3f}"
    typer.echo(f"{run}: homography error {error}, PSNR {figures['psnr']:.1f} dB (held-out episodes)")


@train_app.command("ddpg")
def train_ddpg(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset of expert QuadRoom flights (the buffer's start).")],
    output: Output,
    variant: Annotated[str | None, typer.Option(help="mgh (HER + world model; default), ddpg, ddpg-her or "
                                                     "ddpg-gan.")] = None,
    world_model: Annotated[Path | None, typer.Option(help="A `train gan` run (ddpg-gan and mgh).")] = None,
    real_samples: Annotated[int | None, typer.Option(help="Budget of real samples flown while training "
                                                          "[default: 10000].")] = None,
    offline: Annotated[bool | None, typer.Option("--offline/--online", help="Learn from the dataset (and the "
                                                                            "model) without flying.")] = None,
    horizon: Annotated[int | None, typer.Option(help="Steps of each imagined rollout [default: 3].")] = None,
    eval_every: Annotated[int | None, typer.Option(help="Real samples between evaluations [default: 1000].")] = None,
    eval_episodes: Annotated[int | None, typer.Option(help="Held-out episodes per evaluation "
                                                           "[default: 20].")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of MghConfig fields; flags override it.")] = None,
    overwrite: Overwrite = False,
) -> None:
    """Model-based DDPG with HER and GAN transitions (the paper's Algorithm 2), or a baseline variant.

    Examples:

    `mghdata train ddpg --variant mgh --dataset datasets/room-10k --world-model runs/gan-10k -o runs/mgh-10k`

    `mghdata train ddpg --variant ddpg-her --dataset datasets/room-10k -o runs/her-10k`
    """
    from train.mgh import MghConfig, train

    flags = {"variant": variant, "world_model": str(world_model) if world_model else None,
             "real_samples": real_samples, "offline": offline, "horizon": horizon, "eval_every": eval_every,
             "eval_episodes": eval_episodes, "seed": seed}
    cfg = _build_config(MghConfig, config, flags, dataset=str(dataset), output=str(output))
    run = train(cfg, overwrite=overwrite)
    summary = json.loads((run / "summary.json").read_text())
    final, conv = summary["final"], summary["convergence"]
    reached = conv["samples_to_convergence"]
    typer.echo(f"{run}: {summary['real_samples']} real samples, final success {final['success_rate']:.0%} on "
               f"{final['episodes']} held-out episodes; converged at "
               f"{'never' if reached is None else f'{reached} real samples'} (threshold {conv['threshold']:.0%})")


_DISCRETE_HELP = {
    "a2c": ("Synchronous advantage actor-critic: one coordinator steps --workers envs and makes one update "
            "from all of them.", "mghdata train a2c --env coverage --uavs 4 -o runs/a2c-cov"),
    "a3c": ("Asynchronous advantage actor-critic: --workers concurrent workers push gradients to one shared "
            "model (threads, or Ray actors with --backend ray / --ray-address).",
            "mghdata train a3c --env coverage --workers 16 -o runs/a3c-cov"),
    "adqn": ("Asynchronous double-DQN: concurrent epsilon-greedy workers, a shared Q network and its target "
             "network (eq. 3.5).", "mghdata train adqn --env coverage --workers 16 -o runs/adqn-cov"),
}


def _discrete_command(algo: str):
    def command(
        output: Output,
        env: Annotated[str | None, typer.Option(help="coverage, or a gymnasium id with discrete actions "
                                                     "(e.g. CartPole-v1) [default: coverage].")] = None,
        uavs: Annotated[int | None, typer.Option(help="Coverage: UAV base stations [default: 4].")] = None,
        reward: Annotated[str | None, typer.Option(help="Coverage: sinr (mean user SINR dB) or li2019 "
                                                        "[default: sinr].")] = None,
        steps: Annotated[int | None, typer.Option("--steps", "--episodes",
                                                  help="Training episodes, all workers together "
                                                       "[default: 1000].")] = None,
        workers: Annotated[int | None, typer.Option(help="Parallel envs (a2c) or asynchronous workers "
                                                         "[default: 16].")] = None,
        lr: Annotated[float | None, typer.Option(help="Learning rate [default: 1e-4].")] = None,
        gamma: Annotated[float | None, typer.Option(help="Discount factor [default: 0.9].")] = None,
        update_every: Annotated[int | None, typer.Option(help="Steps between updates [default: 50].")] = None,
        entropy_coef: Annotated[float | None, typer.Option(help="a2c/a3c entropy bonus [default: 0.01].")] = None,
        factored: Annotated[bool | None, typer.Option("--factored/--joint", help="Coverage: per-UAV output heads "
                                                      "summed into the joint action's (5n outputs) or one output "
                                                      "per joint action (5**n, the dissertation's) [default: "
                                                      "joint].")] = None,
        backend: Annotated[str | None, typer.Option(help="a3c/adqn workers: threads or ray "
                                                         "[default: threads].")] = None,
        ray_address: Annotated[str | None, typer.Option(help="Join this Ray cluster (e.g. auto).")] = None,
        seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
        config: Annotated[Path | None, typer.Option(help="YAML file of RLConfig fields; flags override it.")] = None,
        overwrite: Overwrite = False,
    ) -> None:
        import importlib

        from train.discrete import RLConfig

        flags = {"env": env, "uavs": uavs, "reward": reward, "episodes": steps, "workers": workers, "lr": lr,
                 "gamma": gamma, "update_every": update_every, "entropy_coef": entropy_coef, "factored": factored,
                 "backend": backend,
                 "ray_address": ray_address,
                 "seed": seed}
        cfg = _build_config(RLConfig, config, flags, algo=algo, output=str(output))
        run = importlib.import_module(f"train.{algo}").train(cfg, overwrite=overwrite)
        summary = json.loads((run / "summary.json").read_text())
        typer.echo(f"{run}: {summary['episodes']} episodes in {summary['wall_time_s']:.0f} s, moving-average "
                   f"return {summary['final_moving_average']:.2f}")

    text, example = _DISCRETE_HELP[algo]
    command.__doc__ = f"{text}\n\nDefaults are the dissertation's Table 5.1.\n\nExample: `{example}`"
    return command


for _algo in _DISCRETE_HELP:
    train_app.command(_algo)(_discrete_command(_algo))


@train_app.command("bc")
def train_bc(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset converted from a tactical log (rule-based F-16s).")],
    output: Output,
    heads: Annotated[str | None, typer.Option(help="four-worker (one head per tactical group, as the paper "
                                                   "clones; default) or hybrid (one tactical head).")] = None,
    epochs: Annotated[int | None, typer.Option(help="Passes over the training engagements [default: 30].")] = None,
    val_fraction: Annotated[float | None, typer.Option(help="Engagements held out for validation "
                                                             "[default: 0.1].")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of BCConfig fields; flags override it.")] = None,
    overwrite: Overwrite = False,
) -> None:
    """Behaviour-clone the rule-based CGF logs into the PPO actor (the start of `train ppo --init`).

    Example: `mghdata train bc --dataset datasets/cgf-a2g --heads four-worker -o runs/bc-a2g`
    """
    from train.bc import BCConfig, train

    flags = {"heads": heads, "epochs": epochs, "val_fraction": val_fraction, "seed": seed}
    cfg = _build_config(BCConfig, config, flags, dataset=str(dataset), output=str(output))
    run = train(cfg, overwrite=overwrite)
    s = json.loads((run / "summary.json").read_text())
    accuracy = ", ".join(f"{name} {s[f'val_head{i}_accuracy']:.1%}" for i, name in
                         enumerate(["tactical"] if cfg.heads == "hybrid" else ["self", "fire", "message"])
                         if f"val_head{i}_accuracy" in s)
    typer.echo(f"{run}: {s['samples']} samples, best epoch {s['best_epoch']}; held-out accuracy {accuracy or 'n/a'}, "
               f"manoeuvre MSE {s.get('val_manoeuvre_mse', float('nan')):.4f}")


@train_app.command("ppo")
def train_ppo(
    output: Output,
    scenario: Annotated[str | None, typer.Option(help="Tactical scenario: a2a-3v3, a2g-3v3, a2g-3v2 or a YAML "
                                                      "file [default: a2g-3v2].")] = None,
    env: Annotated[str | None, typer.Option(help="A gymnasium env with a Box action space instead (e.g. "
                                                 "Pendulum-v1: the continuous part alone).")] = None,
    algo: Annotated[str | None, typer.Option(help="hybrid (§4.2; default) or four-worker (§4.3).")] = None,
    steps: Annotated[int | None, typer.Option(help="Agent-steps to train for [default: 200000].")] = None,
    init: Annotated[Path | None, typer.Option(help="Start the actor from a `train bc` or `train ppo` run (of "
                                                   "this scenario or another: transfer).")] = None,
    workers: Annotated[int | None, typer.Option(help="Ray actors collecting rollouts [default: 1: no Ray].")] = None,
    ray_address: Annotated[str | None, typer.Option(help="Join this Ray cluster (e.g. auto).")] = None,
    num_envs: Annotated[int | None, typer.Option(help="Scenarios played at once, all workers together "
                                                      "[default: 16].")] = None,
    critic: Annotated[str | None, typer.Option(help="local (decentralised, the paper's; default) or central "
                                                    "(global state + agent index).")] = None,
    shared: Annotated[bool | None, typer.Option("--shared/--per-agent", help="One network for all agents "
                                                "(parameter sharing; default) or one each.")] = None,
    random_start: Annotated[bool | None, typer.Option("--random-start/--constant-start",
                                                      help="Randomised starts [default: constant, as the paper's "
                                                           "RL].")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed [default: 0].")] = None,
    wandb: Annotated[bool | None, typer.Option("--wandb", help="Also log to Weights & Biases, offline, inside "
                                                              "the run folder.")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML file of PPOConfig fields; flags override it.")] = None,
    overwrite: Overwrite = False,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in OUTPUT from its last checkpoint "
                                                          "(to --steps).")] = False,
) -> None:
    """Hybrid or four-worker PPO on a tactical scenario, from scratch or from a BC/PPO policy (--init).

    Defaults are the paper's §5.2: an update every 4000 agent-steps, 50 epochs, policy lr 3e-4, value lr 1e-3,
    std 0.3, horizon 250 per agent.

    Examples:

    `mghdata train ppo --scenario a2g-3v2 --algo four-worker --init runs/bc-a2g -o runs/ppo-a2g-bc`

    `mghdata train ppo --scenario a2a-3v3 --algo hybrid --init runs/ppo-a2g -o runs/ppo-a2a-transfer`

    `mghdata train ppo --scenario a2g-3v2 --workers 2 -o runs/ppo-a2g`
    """
    from train.ppo import PPOConfig, resume_config, train

    if resume:
        cfg = resume_config(output, steps)
    else:
        flags = {"scenario": scenario, "env": env, "algo": algo, "steps": steps, "init": str(init) if init else None,
                 "workers": workers, "ray_address": ray_address, "num_envs": num_envs, "critic": critic,
                 "shared": shared, "random_start": random_start, "seed": seed, "wandb": wandb}
        fixed = {"scenario": None} if env and not scenario else {}
        cfg = _build_config(PPOConfig, config, flags, output=str(output), **fixed)
    run = train(cfg, overwrite=overwrite, resume=resume)
    s = json.loads((run / "summary.json").read_text())
    figures = (f"enemy hit {s['final_enemy_hit']:.0f}, own hit {s['final_own_hit']:.0f}, win rate "
               f"{s['final_win_rate']:.0%}" if "final_enemy_hit" in s else f"return {s.get('final_return', 0):.1f}")
    typer.echo(f"{run}: {s['steps']} agent-steps in {s['wall_time_s']:.0f} s ({s['agent_steps_per_s']:,.0f}/s); "
               f"last {cfg.smoothing} episodes: {figures}")


@eval_app.command("policy")
def eval_policy_command(
    run: Annotated[Path, typer.Argument(help="A `train ddpg` run folder or policy .safetensors file.")],
    episodes: Annotated[int, typer.Option(help="Held-out QuadRoom episodes to fly.")] = 50,
    env: Annotated[str, typer.Option(help="Evaluation env (QuadRoom, the only goal task so far).")] = "QuadRoom",
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Folder for metrics.json.")] = None,
) -> None:
    """Fly a trained policy on held-out QuadRoom seeds: success, collision and time to target.

    Example: `mghdata eval policy runs/mgh-10k --episodes 50`
    """
    from eval.policy import eval_policy

    if env.lower() not in ("quadroom", "mghdata/quadroom-v0"):
        raise BadArgumentError(f"--env {env!r}: policies of `train ddpg` fly QuadRoom")
    if episodes < 1:
        raise BadArgumentError("--episodes must be at least 1")
    r = eval_policy(run, episodes, output)
    time_s = "n/a" if r["time_to_target_s"] is None else f"{r['time_to_target_s']:.1f} s"
    typer.echo(f"{run}: success {r['success_rate']:.0%}, collision {r['collision_rate']:.0%}, timeout "
               f"{r['timeout_rate']:.0%}, mean time to target {time_s} ({r['episodes']} episodes)")


@eval_app.command("study")
def eval_study(
    dataset: Annotated[Path, typer.Option(help="The full expert dataset (subsets are drawn from it).")],
    output: Output,
    rq1: Annotated[bool, typer.Option("--rq1", help="MGH with each of --sizes expert samples.")] = False,
    rq2: Annotated[bool, typer.Option("--rq2", help="ddpg, ddpg-her, ddpg-gan and mgh at the largest size.")]
    = False,
    sizes: Annotated[str, typer.Option(help="Expert-data sizes, comma-separated (the paper's by default).")]
    = "2000,5000,8000,10000",
    seeds: Annotated[int, typer.Option(help="Seeds per setting.")] = 3,
    real_samples: Annotated[int, typer.Option(help="Real samples each run flies.")] = 10_000,
    work: Annotated[Path | None, typer.Option(help="Folder with data-N / gan-N (e.g. an `eval homography "
                                                   "--study` work folder) to reuse [default: OUTPUT/work].")] = None,
    jobs: Annotated[int, typer.Option(help="Runs at once (one process each).")] = 2,
    gan_epochs: Annotated[int, typer.Option(help="Epochs of each world model made here (as `train gan --steps`).")]
    = 20,
    config: Annotated[Path | None, typer.Option(help="YAML file of `train ddpg` settings for every run (e.g. "
                                                     "`policy_average: 0.002`); the study's own (dataset, variant, "
                                                     "world model, real samples, seed, threads) are kept.")] = None,
) -> None:
    """The paper's RQ1 (Figure 3) and RQ2 (Figure 4): success vs real samples, mean ± std over seeds.

    Finished runs in OUTPUT/runs are reused, so an interrupted study resumes (and a study with another
    --config needs another OUTPUT).

    Example: `mghdata eval study --dataset datasets/room --rq1 --rq2 --seeds 3 -o reports/mgh-study`;
    `--rq2 --sizes 2000` compares the four variants with scarce expert data.
    """
    from eval.studies.mgh import STUDY_FIELDS, study
    from train.mgh import MghConfig

    if seeds < 1 or jobs < 1 or gan_epochs < 1:
        raise BadArgumentError("--seeds, --jobs and --gan-epochs must be at least 1")
    sizes_list = _int_list(sizes, "--sizes")
    if not sizes_list or min(sizes_list) < 1:
        raise BadArgumentError(f"--sizes must list positive sample counts, got {sizes!r}")
    overrides = {k: v for k, v in _config_fields(MghConfig, config).items() if k not in STUDY_FIELDS}
    _build_config(MghConfig, None, overrides, dataset=str(dataset), output=str(output), variant="ddpg")  # checks them
    output.mkdir(parents=True, exist_ok=True)
    metrics = study(dataset, output, rq1, rq2, seeds, sizes=tuple(sizes_list), work=work, real_samples=real_samples,
                    gan_epochs=gan_epochs, jobs=jobs, overrides=overrides)
    for key in ("rq1", "rq2"):
        for g in metrics.get(key, []):
            typer.echo(f"{key} {g['label']:>10}: final success {g['final_success']:.0%} ± "
                       f"{g['final_success_std']:.0%}, converged {g['converged_runs']}, "
                       f"samples to convergence {g['samples_to_convergence']}")
    typer.echo(f"report: {output / 'report.html'}")


@eval_app.command("coverage")
def eval_coverage_command(
    runs: Annotated[list[Path] | None, typer.Argument(help="Coverage training runs (one per seed and algorithm).")]
    = None,
    output: Output = Path("reports/coverage"),
    greedy: Annotated[bool, typer.Option("--greedy/--no-greedy", help="Include the greedy baseline.")] = True,
    greedy_runs: Annotated[int, typer.Option(help="Test episodes of the greedy baseline (shadowing seeds).")] = 10,
    overwrite: Overwrite = False,
) -> None:
    """Fly every checkpoint of each run on the fixed test trace; SINR CDFs, outages, training curves and times.

    Example: `mghdata eval coverage runs/a2c-cov runs/a3c-cov runs/adqn-cov --greedy -o reports/coverage`
    """
    from eval.coverage import eval_coverage

    if not runs and not greedy:
        raise BadArgumentError("nothing to evaluate: give runs, or --greedy")
    metrics = eval_coverage(runs or [], output, greedy=greedy, greedy_runs=greedy_runs, overwrite=overwrite)
    for row in metrics["table"]:
        typer.echo(f"{row['algorithm']:>8}: median SINR {row['median_sinr_db']:6.2f} ± "
                   f"{row['median_sinr_db_std']:.2f} dB, outage {row['outage_share']:.0%} ({row['seeds']} seeds)")
    typer.echo(f"-> {output / 'report.html'}")


@eval_app.command("tactical")
def eval_tactical_command(
    runs: Annotated[list[Path], typer.Argument(help="`train bc` / `train ppo` run folders.")],
    output: Output = Path("reports/cgf"),
    episodes: Annotated[int, typer.Option(help="Held-out engagements per run and baseline.")] = 100,
    deterministic: Annotated[bool, typer.Option("--deterministic", help="Fly mean manoeuvres and the most "
                                                                        "likely tactical actions.")] = False,
    smoothing: Annotated[int, typer.Option(help="Episodes in the training curves' moving average.")] = 20,
    overwrite: Overwrite = False,
) -> None:
    """Fly BC and PPO runs against the rule-based F-16s' figures; curves as the paper's Figures 5-8.

    Example: `mghdata eval tactical runs/ppo-a2g-bc runs/ppo-a2g runs/bc-a2g -o reports/cgf`
    """
    from eval.tactical import eval_tactical

    if episodes < 1 or smoothing < 1:
        raise BadArgumentError("--episodes and --smoothing must be at least 1")
    metrics = eval_tactical(runs, output, episodes, smoothing=smoothing, deterministic=deterministic,
                            overwrite=overwrite)
    for scenario, base in metrics["baselines"].items():
        typer.echo(f"{scenario}: rules enemy hit {base['rules']['enemy_hit']:.0f}, random "
                   f"{base['random']['enemy_hit']:.0f}")
    for r in metrics["runs"]:
        typer.echo(f"{r['run']} ({r['stage']}, {r['scenario']}): enemy hit {r['enemy_hit']:.0f} ± "
                   f"{r['enemy_hit_std']:.0f}, own hit {r['own_hit']:.0f}, win rate {r['win_rate']:.0%}")
    typer.echo(f"-> {Path(output) / 'report.html'}")


@eval_app.command("homography")
def eval_homography_command(
    dataset: Annotated[Path, typer.Option(help="LeRobot dataset to score on (held-out data).")],
    output: Output,
    world_model: Annotated[list[Path] | None, typer.Option(help="World-model run(s) to score.")] = None,
    study: Annotated[str | None, typer.Option(help="Sizes for the RQ3 study, e.g. 2000,5000,8000,10000.")] = None,
    val: Annotated[Path | None, typer.Option(help="Study only: held-out dataset (default: 15% of DATASET).")] = None,
    steps: Annotated[int, typer.Option(help="Study only: training epochs per model.")] = 20,
    pairs: Annotated[int, typer.Option(help="Transitions to score per model.")] = 500,
    tau: Annotated[float, typer.Option(help="Reprojection error (pixels) that counts as completely wrong.")] = 3.0,
    min_inliers: Annotated[int, typer.Option(help="Inliers a homography needs to count.")] = 10,
    upscale: Annotated[int, typer.Option(help="Upscale frames before SIFT (2 or 4 for low-texture footage).")] = 1,
    overwrite: Overwrite = False,
) -> None:
    """Homography similarity of world models (the paper's RQ3), with PSNR, SSIM, state error and drift.

    Examples:

    `mghdata eval homography --world-model runs/gan-8k --dataset datasets/room-val -o reports/gan-8k`

    `mghdata eval homography --study 2000,5000,8000,10000 --dataset datasets/room -o reports/rq3`
    """
    from eval.homography import HomographyConfig
    from eval.studies.rq3 import study as run_study
    from eval.world_model import eval_homography

    cfg = HomographyConfig(tau=tau, min_inliers=min_inliers, upscale=upscale)
    if study is not None:
        metrics = run_study(dataset, output, _int_list(study, "--study") or [], val=val, epochs=steps, pairs=pairs,
                            overwrite=overwrite)
        for row in metrics["rows"]:
            h = row["homography"]
            typer.echo(f"{row['model']:>4} {row['size']:>6}: error {h['error_mean']:.3f} ± {h['error_std']:.3f}")
    else:
        if not world_model:
            raise BadArgumentError("give --world-model RUN (one or more) or --study SIZES")
        metrics = eval_homography(world_model, dataset, output, pairs=pairs, cfg=cfg, overwrite=overwrite)
        for name, figures in metrics["models"].items():
            h = figures["homography"]
            typer.echo(f"{name}: error {h['error_mean']:.3f} ± {h['error_std']:.3f} over {h['scored']} pairs "
                       f"({h['generated_failed']} failed, {h['real_unscorable']} unscorable)")
    typer.echo(f"report -> {Path(output) / 'report.html'}")


def main() -> None:
    """Entry point: one line for user errors, 130 for Ctrl-C, tracebacks only for bugs."""
    import os

    # lerobot's dataset edits print tqdm bars per file; our commands show their own.
    os.environ.setdefault("TQDM_DISABLE", "1")
    import cv2

    cv2.setNumThreads(1)  # OpenCV's thread pool only costs on the small images the simulator renders
    try:
        code = app(standalone_mode=False)
    except MghdataError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except (KeyboardInterrupt, click.exceptions.Abort):
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
