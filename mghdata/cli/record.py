"""``mghdata record`` (fly and log: the QuadRoom sim, a Tello, an autopilot, the coverage and tactical sims) and
``mghdata target`` (the printable marker)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from mghdata.cli.app import Output, Overwrite, app, finish_recording
from mghdata.cli.app import camera_size as parse_camera_size
from mghdata.cli.options import checked
from mghdata.errors import BadArgumentError
from mghdata.schema import NON_NEGATIVE, POSITIVE, SEED, Bounds, check_fits


class Source(StrEnum):
    sim = "sim"
    coverage = "coverage"
    tactical = "tactical"
    tello = "tello"
    mavlink = "mavlink"


@app.command()
@checked()
def record(
    ctx: typer.Context,
    output: Output,
    source: Annotated[Source, typer.Option(help="What flies: sim (the QuadRoom quadcopter), coverage (UAV "
                                                "base stations), tactical (the air-combat CGF "
                                                "simulator), tello (a Tello / RoboMaster TT over "
                                                "its SDK) or mavlink (an ArduPilot / PX4 autopilot); "
                                                "the real ones behind the safety guard.")] = Source.sim,
    pilot: Annotated[str, typer.Option(help="sim: expert (scripted, human-like), random, keyboard or policy:RUN "
                                            "(a `train ddpg` run); coverage: policy:RUN, gradient, oracle, "
                                            "static or random; tactical: rules (= expert, the rule-based F-16s), "
                                            "random or policy:RUN (a `train bc`/`train ppo` run).")] = "expert",
    samples: Annotated[int | None, typer.Option(help="Stop after this many control steps (finishing the "
                                                     "episode)."), POSITIVE] = None,
    episodes: Annotated[int | None, typer.Option(help="Stop after this many episodes."), POSITIVE] = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds of flight."), POSITIVE] = None,
    seed: Annotated[int | None, typer.Option(help="Seed: the same seed flies the same flights."), SEED] = None,
    max_steps: Annotated[int, typer.Option(help="Episode time limit in control steps (0.2 s each); tactical: "
                                                "1 s steps, default the scenario's (250)."), POSITIVE] = 100,
    camera_size: Annotated[str, typer.Option(help="Simulated camera resolution WxH (the Tello's is "
                                                  "960x720).")] = "320x240",
    camera_fps: Annotated[float, typer.Option(help="Simulated camera rate; a multiple of the 5 Hz "
                                                   "control rate."), POSITIVE] = 15.0,
    wind: Annotated[float, typer.Option(help="Mean wind speed in m/s (simulator)."), NON_NEGATIVE] = 0.0,
    gust: Annotated[float, typer.Option(help="Wind gust standard deviation in m/s (simulator)."),
                    NON_NEGATIVE] = 0.0,
    test_trace: Annotated[bool, typer.Option("--test-trace", help="coverage: fly `eval coverage`'s test (the "
                                                                  "fixed trace, 500 warm-up steps unlogged, "
                                                                  "2,000 logged).")] = False,
    preset: Annotated[str, typer.Option(help="coverage: li2019 (the original code's environment) or "
                                             "dissertation; a policy:RUN flies its own.")] = "li2019",
    scenario: Annotated[str, typer.Option(help="tactical: a built-in scenario (a2a-3v3, a2g-3v3, a2g-3v2) or a "
                                               "scenario YAML file.")] = "a2a-3v3",
    random_starts: Annotated[bool, typer.Option("--random-starts", help="tactical: randomise every episode's "
                                                                        "start (the scenario's randomise: "
                                                                        "block).")] = False,
    num_envs: Annotated[int, typer.Option(help="tactical: episodes flown at once (vectorised)."),
                        Bounds(1, 4096)] = 16,
    image_every: Annotated[int, typer.Option(help="tactical: a top-down picture (/tactical/image) and the "
                                                  "3-D scene (/scene) every N steps (0: neither, ~5x faster)."),
                           NON_NEGATIVE] = 1,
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
        _record_coverage(output, pilot, episodes or 1, seed, test_trace, preset, overwrite)
        return
    if source == Source.tactical:
        if samples is not None or duration is not None:
            raise BadArgumentError("--source tactical records whole episodes: give --episodes")
        given = ctx.get_parameter_source("max_steps")   # the default (100) is the quadcopter's, not a scenario's
        _record_tactical(output, pilot, 1 if episodes is None else episodes, seed, scenario, random_starts,
                         num_envs, None if given is not None and given.name == "DEFAULT" else max_steps, image_every,
                         overwrite)
        return
    from mghdata.outputs import check_output
    from mghdata.recorder import RecordBudget
    from mghdata.recorder import record as run_record
    from mghdata.vehicles.make import make_vehicle
    from train.pilots import quad_pilot

    budget = RecordBudget(samples=samples, episodes=episodes, duration=duration, max_steps=max_steps)
    settings = dict(camera_size=parse_camera_size(camera_size), camera_fps=camera_fps, wind=wind, gust=gust,
                    realtime=pilot == "keyboard",  # a person flies at the speed of the clock
                    tello_host=tello_host, mavlink_url=mavlink_url, camera=camera)
    vehicle = make_vehicle("sim", **settings) if source == Source.sim else None  # bad settings fail first
    flyer = quad_pilot(pilot)
    check_output(output, overwrite)  # before a real vehicle is connected to
    with recording(output, overwrite) as log:
        if vehicle is None:
            vehicle = make_vehicle(source.value, **settings)
        with vehicle:  # a Tello or an autopilot lands and lets go of its link whatever happens
            summary = run_record(vehicle, flyer, log, budget, seed=seed, source=source.value)
        _refuse_empty(log, summary.interrupted)
    finish_recording(f"{summary.episodes} episodes, {summary.samples} samples, success rate "
                     f"{summary.success_rate:.0%} -> {summary.path}", summary.interrupted)


def _record_coverage(output: Path, pilot: str, episodes: int, seed: int | None, test_trace: bool, preset: str,
                     overwrite: bool) -> None:
    from mghdata.coverage.env import CoverageEnv
    from mghdata.coverage.log import record_coverage
    from mghdata.coverage.protocol import WARMUP_STEPS, test_env
    from train.pilots import coverage_pilot

    act, settings = coverage_pilot(pilot, seed, deterministic=test_trace)
    settings = {"preset": preset, **settings}
    try:
        env = test_env(settings) if test_trace else CoverageEnv(**settings)
    except (TypeError, ValueError) as exc:
        raise BadArgumentError(f"coverage env: {exc}") from None
    with recording(output, overwrite) as log:
        rec = record_coverage(env, act, log, episodes, seed=seed, pilot_name=pilot,
                              warmup=WARMUP_STEPS if test_trace else 0)
        _refuse_empty(log, rec.interrupted)
    finish_recording(f"{rec.episodes} episodes, {rec.steps} steps, mean SINR {rec.mean_sinr_db:.2f} dB -> "
                     f"{rec.path}", rec.interrupted)


def _record_tactical(output: Path, pilot: str, episodes: int, seed: int | None, scenario: str, random_starts: bool,
                     num_envs: int, max_steps: int | None, image_every: int, overwrite: bool) -> None:
    from mghdata.tactical.log import make_env, record_tactical
    from train.pilots import tactical_pilot

    make_env(scenario, 1, random_starts, max_steps)  # a bad scenario or argument fails before any file is touched
    flyer = tactical_pilot(pilot, seed)
    if episodes < 1:
        raise BadArgumentError(f"--episodes must be at least 1, got {episodes}")
    if num_envs < 1:
        raise BadArgumentError(f"--num-envs must be at least 1, got {num_envs}")
    with recording(output, overwrite) as log:
        rec = record_tactical(scenario, log, episodes, flyer, seed=seed, random_start=random_starts,
                              num_envs=num_envs, max_steps=max_steps, image_every=image_every,
                              pilot_name={"expert": "rules"}.get(pilot, pilot))
        _refuse_empty(log, rec.interrupted)
    outcomes = ", ".join(f"{k} {v}" for k, v in sorted(rec.outcomes.items()))
    finish_recording(f"{rec.episodes} episodes ({outcomes}), {rec.samples} samples in {rec.wall_s:.1f} s "
                     f"({rec.samples_per_s:,.0f} samples/s) -> {rec.path}", rec.interrupted)


@contextmanager
def recording(output: Path, overwrite: bool) -> Iterator[Path]:
    """Record at ``output`` itself, claimed: a second ``record`` to the same ``-o`` is refused while this one
    runs. The log is written where it stays, so what a ``kill -9`` leaves is where the user looks (and
    ``mghdata dataset recover`` salvages it); a recording cut short (Ctrl-C, SIGTERM, a lost link) is closed
    there with everything it captured. One that fails or stops before its first message leaves nothing at
    ``output``, and an output it was to replace (``--overwrite``) stays as it was until then."""
    from mghdata.outputs import output_in_place

    with output_in_place(output, overwrite, complete=has_messages) as log:
        yield log


def has_messages(log: Path) -> bool:
    """Whether ``log`` holds at least one message, finished or cut short (what ``dataset recover`` salvages)."""
    import struct

    import zstandard
    from mcap.exceptions import McapError
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    try:
        with open(log, "rb") as f:
            return any(isinstance(record, Message) for record in StreamReader(f).records)
    except (OSError, ValueError, EOFError, struct.error, McapError, zstandard.ZstdError):
        return False  # cut short: whether a message came before the cut is what counts, and none did


def _refuse_empty(log: Path, interrupted: bool) -> None:
    """A recording stopped before its first message is not kept: say so, and exit 130 (nothing is moved)."""
    if interrupted and not has_messages(log):
        typer.echo("interrupted before anything was recorded; nothing written", err=True)
        raise typer.Exit(130)


@app.command()
@checked()
def target(output: Output, pixels: Annotated[int, typer.Option(help="Image side in pixels."), Bounds(100)] = 2000,
           overwrite: Overwrite = False) -> None:
    """Write the printable target marker (ArUco 4x4_50, id 0) as a PNG.

    Print it so the black square is 0.8 m high (or set the room's target size to match).

    Example: `mghdata target -o target.png`
    """
    import cv2

    from mghdata.outputs import check_output, staged_output
    from mghdata.quadroom.target import marker_image

    if not cv2.haveImageWriter(str(output)):
        raise BadArgumentError(f"{output}: not an image file name OpenCV can write (give .png, .jpg, .bmp or .tif)")
    check_fits(3 * pixels**2, f"--pixels {pixels}")
    check_output(output, overwrite)
    _, image = cv2.imencode(output.suffix, cv2.cvtColor(marker_image(pixels), cv2.COLOR_RGB2BGR))
    with staged_output(output, overwrite) as staging:
        staging.write_bytes(image.tobytes())
    typer.echo(f"target marker -> {output}")
