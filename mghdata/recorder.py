"""The recorder: fly a ``Vehicle`` with a ``Pilot`` and log everything to MCAP.

Per control tick it logs the camera frames since the last tick (and, from a vehicle
that streams H.264, its access units as received on ``/camera/video``), the telemetry,
the pose, the target label of the latest frame, and the pilot's action. One
*sample* is one control step (observation, action, next observation), the unit
of the paper's 2K/5K/8K/10K datasets. Ctrl-C and SIGTERM stop after the tick in progress
and close the file cleanly; the episode in progress ends with outcome ``interrupted``.
Behind a safety guard, its events go to ``/safety/events``; an episode it lands ends
with outcome ``safety``, a grounding ends the recording, and Ctrl-C lands the
vehicle before the file is closed. A lost link (``LinkLostError``) or another vehicle
failure (``VehicleError``) ends the episode with outcome ``link_lost`` / ``vehicle_error``
and an event of that name on ``/safety/events``, closes the file with everything captured
so far, and is raised on.
"""

from __future__ import annotations

import signal
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from mghdata import __version__
from mghdata.errors import BadArgumentError, LinkLostError, VehicleError
from mghdata.log.reader import decode_image
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_DETECTION, TOPIC_EPISODE, TOPIC_SAFETY_EVENTS, TOPIC_STATE
from mghdata.log.writer import FlightLogWriter, encode_image
from mghdata.quadroom.pilots import Pilot
from mghdata.quadroom.target import DESIRED_GOAL, TargetDetector, TargetLabel, goal_reached
from mghdata.vehicles.base import ACTION_NAMES, STATE_NAMES, VIDEO_KEY, Observation, Vehicle
from mghdata.vehicles.guard import SAFETY_EVENTS_KEY, SafetyGuard


@dataclass(frozen=True)
class RecordBudget:
    """When to stop: after ``samples`` steps, ``episodes`` episodes or ``duration`` seconds."""

    samples: int | None = None
    episodes: int | None = None
    duration: float | None = None
    max_steps: int = 100
    """Episode time limit in control steps (100 = 20 s at 5 Hz)."""

    def __post_init__(self) -> None:
        given = [v for v in (self.samples, self.episodes, self.duration) if v is not None]
        if len(given) != 1:
            raise BadArgumentError("give exactly one of --samples, --episodes, --duration")
        if given[0] <= 0:
            raise BadArgumentError(f"the recording budget must be positive, got {given[0]}")
        if self.max_steps < 1:
            raise BadArgumentError("--max-steps must be at least 1")


@dataclass
class RecordSummary:
    path: Path
    episodes: int = 0
    samples: int = 0
    outcomes: Counter = field(default_factory=Counter)
    interrupted: bool = False

    @property
    def success_rate(self) -> float:
        return self.outcomes["success"] / self.episodes if self.episodes else 0.0


class StopRequest:
    """Ctrl-C and SIGTERM ask the recorder to stop after the tick in progress.

    Stopping only between ticks keeps every logged observation whole (state,
    label and frames together). A second Ctrl-C stops at once.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> StopRequest:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave signals alone
                break
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class Recorder:
    """Writes one vehicle's flights into one open log."""

    def __init__(self, log: FlightLogWriter, detector: TargetDetector | None = None) -> None:
        self.log = log
        self.detector = detector or TargetDetector()
        self._latest_jpeg: bytes | None = None  # a tick without a new frame is labelled on the last one

    def observation(self, obs: Observation, episode: int, step: int) -> bool:
        """Label and log one observation; return whether it is a success.

        The label is detected on the frame as logged (decoded from its JPEG), so
        ``dataset relabel`` reproduces every label of a recording exactly.
        """
        self.safety_events(obs.extras.pop(SAFETY_EVENTS_KEY, []), episode, step)
        for t_ns, access_unit in obs.extras.pop(VIDEO_KEY, []):  # a streaming vehicle's H.264, kept raw
            self.log.write_video(t_ns, access_unit)
        for frame in obs.frames:
            self._latest_jpeg = encode_image(frame.image, quality=self.log.jpeg_quality)
            self.log.write_image(frame.timestamp_ns, self._latest_jpeg)
        t = obs.timestamp_ns
        state = {"episode": episode, "step": step, "velocity": obs.state[:3].tolist(),
                 "acceleration": obs.state[3:6].tolist(), "collided": obs.collided}
        if obs.position is not None:
            state["position"] = obs.position.tolist()
        if obs.attitude is not None:
            state["attitude"] = obs.attitude.tolist()
            if obs.position is not None:
                self.log.write_pose(t, obs.position, obs.attitude)
        if obs.extras:
            state["extras"] = obs.extras
        self.log.write_json(TOPIC_STATE, t, state)
        obs.label = (TargetLabel(False) if self._latest_jpeg is None
                     else self.detector.detect(decode_image(self._latest_jpeg)))
        success = bool(goal_reached(obs.label.as_goal(), DESIRED_GOAL))
        self.log.write_json(TOPIC_DETECTION, t, {
            "episode": episode, "step": step, "visible": obs.label.visible,
            "center": _f32([obs.label.cx, obs.label.cy]), "size": _f32([obs.label.size])[0],
            "success": success, "reward": float(success), "detector": "aruco"})
        return success

    def action(self, t: int, action: np.ndarray, episode: int, step: int) -> None:
        action = np.asarray(action, np.float32)
        self.log.write_json(TOPIC_ACTION, t, {"episode": episode, "step": step,
                                              "names": list(ACTION_NAMES), "values": action.tolist()})

    def episode_event(self, t: int, episode: int, event: str, **fields: object) -> None:
        self.log.write_json(TOPIC_EPISODE, t, {"episode": episode, "event": event, **fields})

    def safety_events(self, events: list[dict], episode: int, step: int | None = None) -> None:
        """Log the safety guard's events, each at its own time."""
        tick = {"episode": episode} if step is None else {"episode": episode, "step": step}
        for event in events:
            self.log.write_json(TOPIC_SAFETY_EVENTS, event["time_ns"],
                                {**tick, "event": event["event"], "detail": event["detail"]})


def _f32(values: list[float]) -> list[float]:
    return np.asarray(values, np.float32).tolist()


def recording_metadata(vehicle: Vehicle, pilot: Pilot, source: str, seed: int | None,
                       budget: RecordBudget, scenario: str = "quadroom") -> dict:
    return {
        "source": source, "pilot": pilot.name, "seed": seed, "scenario": scenario,
        "software_version": __version__, "max_steps": budget.max_steps,
        "action_names": list(ACTION_NAMES), "state_names": list(STATE_NAMES),
        "desired_goal": DESIRED_GOAL.tolist(), **vehicle.describe(),
    }


def record(vehicle: Vehicle, pilot: Pilot, path: str | Path, budget: RecordBudget,
           seed: int | None = None, source: str = "sim", progress: bool = True) -> RecordSummary:
    """Fly episodes until the budget is spent; always leaves a finished MCAP at ``path``."""
    summary = RecordSummary(Path(path))
    guard = vehicle if isinstance(vehicle, SafetyGuard) else None
    meta = recording_metadata(vehicle, pilot, source, seed, budget)
    with FlightLogWriter(path, meta) as log, StopRequest() as stop, _progress(budget, progress) as bar:
        recorder = Recorder(log)
        start_ns: int | None = None
        episode = t = 0
        in_progress = False
        try:
            while not (_spent(budget, summary, start_ns, t) or stop.requested or (guard and guard.grounded_by)):
                episode_seed = None if seed is None else seed * 1_000_003 + episode
                pilot.reset(episode_seed)
                obs = vehicle.start_episode(episode_seed)
                t = obs.timestamp_ns
                start_ns = t if start_ns is None else start_ns
                recorder.episode_event(t, episode, "start", seed=episode_seed)
                in_progress = True
                recorder.observation(obs, episode, 0)
                outcome = "timeout"
                for step in range(budget.max_steps):
                    # float32 throughout, so the LeRobot view keeps every logged value exactly.
                    action = np.asarray(pilot.act(obs), dtype=np.float32)
                    vehicle.command(action)
                    recorder.action(t, action, episode, step)
                    obs = vehicle.observe()
                    t = obs.timestamp_ns
                    success = recorder.observation(obs, episode, step + 1)
                    summary.samples += 1
                    bar.advance(budget, samples=1, seconds=(t - start_ns) / 1e9)
                    landed = guard is not None and guard.landed_by is not None
                    if success or obs.collided or landed:
                        outcome = "success" if success else "collision" if obs.collided else "safety"
                        break
                    if stop.requested:
                        outcome = "interrupted"
                        break
                vehicle.end_episode()
                recorder.episode_event(t, episode, "end", outcome=outcome, steps=step + 1)
                in_progress = False
                summary.episodes += 1
                summary.outcomes[outcome] += 1
                bar.advance(budget, episodes=1)
                episode += 1
            summary.interrupted = stop.requested
        except KeyboardInterrupt:
            summary.interrupted = True
            if in_progress:
                recorder.episode_event(t, episode, "end", outcome="interrupted")
                summary.outcomes["interrupted"] += 1
                summary.episodes += 1
        except VehicleError as exc:
            kind = "link_lost" if isinstance(exc, LinkLostError) else "vehicle_error"
            recorder.safety_events([{"event": kind, "time_ns": t, "detail": {"error": str(exc)}}], episode)
            if in_progress:
                recorder.episode_event(t, episode, "end", outcome=kind)
            raise
        finally:
            pilot.close()
        if summary.interrupted and guard is not None:
            guard.emergency_land("interrupted")
            recorder.safety_events(guard.take_events(), max(summary.episodes - 1, 0))
    return summary


def _spent(budget: RecordBudget, summary: RecordSummary, start_ns: int | None, t: int) -> bool:
    if budget.samples is not None:
        return summary.samples >= budget.samples
    if budget.episodes is not None:
        return summary.episodes >= budget.episodes
    return start_ns is not None and (t - start_ns) / 1e9 >= budget.duration


class _Bar:
    """A rich progress bar over whichever budget unit was chosen."""

    def __init__(self, progress: Progress | None, budget: RecordBudget) -> None:
        self.progress = progress
        unit, total = next((u, v) for u, v in (("samples", budget.samples), ("episodes", budget.episodes),
                                                 ("seconds", budget.duration)) if v is not None)
        self.unit = unit
        self.task = progress.add_task(f"recording {unit}", total=total) if progress else None

    def advance(self, budget: RecordBudget, samples: int = 0, episodes: int = 0,
                seconds: float | None = None) -> None:
        if self.progress is None:
            return
        if self.unit == "seconds" and seconds is not None:
            self.progress.update(self.task, completed=seconds)
        else:
            self.progress.advance(self.task, {"samples": samples, "episodes": episodes}.get(self.unit, 0))


@contextmanager
def _progress(budget: RecordBudget, enabled: bool) -> Iterator[_Bar]:
    if not enabled:
        yield _Bar(None, budget)
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=False) as progress:
        yield _Bar(progress, budget)
