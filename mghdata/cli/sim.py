"""``mghdata sim tactical`` (fly or replay one engagement) and ``mghdata emulate tello|mavlink`` (a real vehicle's
wire protocol on this machine, flown by the simulator)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mghdata.cli.app import Overwrite, emulate_app, sim_app
from mghdata.cli.app import camera_size as camera_size_of
from mghdata.cli.options import checked
from mghdata.errors import BadArgumentError
from mghdata.schema import NON_NEGATIVE, PORT, POSITIVE, SEED, Bounds


@sim_app.command("tactical")
@checked()
def sim_tactical(
    scenario: Annotated[str, typer.Option(help="A built-in scenario (a2a-3v3, a2g-3v3, a2g-3v2) or a scenario "
                                               "YAML file.")] = "a2a-3v3",
    pilot: Annotated[str, typer.Option(help="Who flies the agents: rules (the rule-based F-16s), random or "
                                            "policy:RUN (a `train bc`/`train ppo` run).")] = "rules",
    seed: Annotated[int | None, typer.Option(help="Seed: the same seed flies the same episode."), SEED] = None,
    random_start: Annotated[bool, typer.Option("--random-start", help="Randomise the start.")] = False,
    max_steps: Annotated[int | None, typer.Option(help="Episode horizon in 1 s steps (default: the "
                                                       "scenario's, 250)."), POSITIVE] = None,
    render: Annotated[Path | None, typer.Option(help="Write a self-contained HTML replay (animated top-down "
                                                     "view, readout, event list) here.")] = None,
    from_log: Annotated[Path | None, typer.Option(help="Replay an episode of this tactical log instead of "
                                                       "flying one.")] = None,
    episode: Annotated[int, typer.Option(help="With --from-log: which episode."), NON_NEGATIVE] = 0,
    size: Annotated[int, typer.Option(help="Replay picture size in pixels.")] = 480,
    follow_view: Annotated[bool, typer.Option("--follow-view", help="Replay: zoom with the fight instead of one "
                                                                    "fixed view of the whole engagement.")] = False,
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
        typer.echo(f"replay -> {write_replay(engagement, render, size=size, overwrite=overwrite, follow=follow_view)}")


@emulate_app.command("tello")
@checked()
def emulate_tello(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="SDK command port."), PORT] = 8889,
    loss: Annotated[float, typer.Option(help="Probability of dropping each datagram."),
                    Bounds(0, 1, high_open=True)] = 0.0,
    latency: Annotated[float, typer.Option(help="Seconds of delay on everything sent."), NON_NEGATIVE] = 0.0,
    drop_after: Annotated[float | None, typer.Option(help="Go silent after this many seconds (a lost "
                                                          "link)."), NON_NEGATIVE] = None,
    video_stall_after: Annotated[float | None, typer.Option(help="Stop sending video after this many seconds "
                                                                 "(state and replies go on)."), NON_NEGATIVE] = None,
    video_stall_for: Annotated[float | None, typer.Option(help="How long the video stall lasts (default: for "
                                                               "good)."), POSITIVE] = None,
    camera_size: Annotated[str, typer.Option(help="Video resolution WxH.")] = "960x720",
) -> None:
    """A Tello on this machine until Ctrl-C: SDK commands, 10 Hz state to port 8890, H.264 to port 11111.

    Example: `mghdata emulate tello`, then in another terminal `mghdata record --source tello --tello-host
    127.0.0.1 --pilot random --duration 20 -o flights/emulated.mcap`
    """
    import time

    from mghdata.vehicles.emulators.tello import TelloEmulator, TelloEmulatorConfig

    if video_stall_for is not None and video_stall_after is None:
        raise BadArgumentError("--video-stall-for needs --video-stall-after")
    config = TelloEmulatorConfig(host=host, command_port=port, camera_size=camera_size_of(camera_size), loss=loss,
                                 latency_s=latency, drop_after_s=drop_after, video_stall_after_s=video_stall_after,
                                 video_stall_for_s=video_stall_for)
    with TelloEmulator(config):
        typer.echo(f"Tello emulator on {host}:{port} (state -> port {config.state_port}, video -> port "
                   f"{config.video_port}); Ctrl-C stops it")
        while True:
            time.sleep(1)


@emulate_app.command("mavlink")
def emulate_mavlink(
    url: Annotated[str | None, typer.Option(help="Where to serve: ardupilot listens on tcp:HOST:PORT "
                                                 "(tcp:127.0.0.1:5760, as its SITL), px4 sends from "
                                                 "udp:HOST:PORT (udp:127.0.0.1:14580, as its SITL's offboard "
                                                 "link).")] = None,
    client: Annotated[str, typer.Option(help="px4: the ground station's HOST:PORT, which HEARTBEATs go to until "
                                             "it is heard (it listens with udpin:HOST:PORT); datagrams from other "
                                             "hosts are ignored.")] = "127.0.0.1:14540",
    arm_ready: Annotated[float, typer.Option(help="Seconds after start before arming is accepted (SITL: "
                                                  "~40).")] = 0.0,
    origin_delay: Annotated[float, typer.Option(help="Seconds after start before the local position and GUIDED "
                                                     "(SITL: ~18).")] = 0.0,
    drop_after: Annotated[float | None, typer.Option(help="Go silent after this many seconds (a lost "
                                                          "link).")] = None,
    autopilot: Annotated[str, typer.Option(help="ardupilot (ArduCopter over TCP: GUIDED, NAV_TAKEOFF) or px4 "
                                                "(over UDP: OFFBOARD, PX4 modes).")] = "ardupilot",
) -> None:
    """An ArduCopter (MAVLink 2 over TCP) or a PX4 (over UDP) on this machine until Ctrl-C, flown by the QuadRoom
    physics.

    Example: `mghdata emulate mavlink`, then in another terminal `mghdata record --source mavlink --pilot random
    --duration 20 -o flights/emulated.mcap` (or `mavproxy.py --master tcp:127.0.0.1:5760`). A PX4:
    `mghdata emulate mavlink --autopilot px4`, then `mghdata record --source mavlink --mavlink-url
    udpin:127.0.0.1:14540 --pilot random --duration 20 -o flights/px4.mcap`
    """
    import time

    from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig

    transport = "udp" if autopilot == "px4" else "tcp"
    where = {}
    if url is not None:
        kind, _, address = url.partition(":")
        host, _, port = address.rpartition(":")
        if kind != transport or not host or not port.isdigit():
            raise BadArgumentError(f"--url for {autopilot} must look like {transport}:127.0.0.1:"
                                   f"{14580 if transport == 'udp' else 5760}, got {url!r}")
        where = {"host": host, "port": int(port)}
    client_host, _, client_port = client.rpartition(":")
    if not client_host or not client_port.isdigit():
        raise BadArgumentError(f"--client must look like 127.0.0.1:14540, got {client!r}")
    if arm_ready < 0 or origin_delay < 0:
        raise BadArgumentError(f"--arm-ready and --origin-delay must be at least 0, got {arm_ready} and "
                               f"{origin_delay}")
    config = MavlinkEmulatorConfig(**where, client_host=client_host, client_port=int(client_port),
                                   arm_ready_s=arm_ready, origin_s=origin_delay, drop_after_s=drop_after,
                                   autopilot=autopilot)
    with MavlinkEmulator(config) as emulator:
        if transport == "udp":
            served = (f"UDP {config.host}:{emulator.port} -> {client_host}:{client_port} (connect with "
                      f"{emulator.url})")
        else:
            served = emulator.url
        name = "PX4" if autopilot == "px4" else "ArduCopter"
        typer.echo(f"MAVLink emulator ({name}, system 1) on {served}; Ctrl-C stops it")
        while True:
            time.sleep(1)
