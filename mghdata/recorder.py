"""The recorder: fly a ``Vehicle`` with a ``Pilot`` and log everything to MCAP.

Per control tick it logs the camera frames since the last tick (and, from a vehicle
that streams H.264, its access units as received on ``/camera/video``), the telemetry,
the pose, the target label of the latest frame, and the pilot's action. One
*sample* is one control step (observation, action, next observation), the unit
of the paper's 2K/5K/8K/10K datasets. Ctrl-C and SIGTERM stop after the tick in progress
and close the file cleanly; the episode in progress ends with outcome ``interrupted``.
Behind a safety guard, its events go to ``/safety/events``; an episode it lands ends
with outcome ``safety``, a grounding ends the recording, a MAVLink vehicle's own
modes, arming and STATUSTEXTs go to ``/mavlink/events``, and Ctrl-C lands the
vehicle before the file is closed. A lost link (``LinkLostError``) or another vehicle
failure (``VehicleError``) ends the episode with outcome ``link_lost`` / ``vehicle_error``
and an event of that name on ``/safety/events``, closes the file with everything captured
so far, and is raised on.

The control thread encodes only each tick's latest frame (its label needs the JPEG); the
other frames are encoded and every message written on the log's own thread (``QueuedLog``),
so a loaded machine does not stretch the control tick.
"""

from __future__ import annotations

import signal
import threading
from collections import Counter, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from mghdata import __version__
from mghdata.errors import BadArgumentError, LinkLostError, VehicleError
from mghdata.log.mavlink_events import EVENT_SCHEMA, TOPIC_EVENTS
from mghdata.log.reader import decode_image
from mghdata.log.schemas import TOPIC_ACTION, TOPIC_DETECTION, TOPIC_EPISODE, TOPIC_SAFETY_EVENTS, TOPIC_STATE
from mghdata.log.writer import FlightLogWriter, encode_image
from mghdata.quadroom.pilots import Pilot
from mghdata.quadroom.target import DESIRED_GOAL, TargetDetector, TargetLabel, goal_reached
from mghdata.vehicles.base import ACTION_NAMES, MAVLINK_EVENTS_KEY, STATE_NAMES, VIDEO_KEY, Observation, Vehicle
from mghdata.vehicles.guard import SAFETY_EVENTS_KEY, SafetyGuard

RECORDER_METADATA = "mghdata.recorder"
"""Metadata record written at close: frames logged and dropped, the backlog they went through."""
FRAME_BACKLOG = 30
"""Frames that may wait for the log's thread: a second of 30 fps video, ~60 MB at 960x720."""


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
    frames_dropped: int = 0
    """Camera frames the log's thread could not keep up with (never a labelled one): see ``QueuedLog``."""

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


@dataclass(eq=False)
class QueuedFrame:
    """A camera frame on its way to the log: RGB pixels to encode there, its JPEG, or ``None`` once dropped."""

    timestamp_ns: int
    data: np.ndarray | bytes | None


Write = Callable[[], None] | QueuedFrame


class QueuedLog:
    """A ``FlightLogWriter`` written by one thread of its own, so encoding and writing stay off the control tick.

    ``submit`` takes one tick's writes at once (an observation: frames, pose, state and label
    together) and the thread makes them in the order given, alone: the file holds the messages an
    inline writer would write, in the same order (the MCAP writer is not thread-safe, and this
    project's readers take a tick's frames to come before its state and label in file order).

    At most ``backlog`` frames wait. A tick that finds the backlog full drops the oldest raw frame
    waiting when ``drop`` is set (a vehicle on the clock: waiting would stretch the control tick
    that the queue is there to keep short), counted in ``frames_dropped``. A tick's latest frame,
    the one its label is detected on, arrives already encoded and is never dropped, so every logged
    observation stays whole and the training view (one frame per tick) loses nothing; a streaming
    vehicle's H.264 keeps every frame anyway. On simulated time (``drop=False``), and when only
    encoded frames wait (the disk, not the encoder, is behind), the caller waits for room, as an
    inline write would have; a failure of the thread ends the wait and is raised. ``backlog=0``
    writes inline on the caller's thread. ``close`` makes every write submitted before it, through a
    second Ctrl-C too, so a recording stopped at any point is a readable MCAP of all it captured.
    """

    def __init__(self, log: FlightLogWriter, backlog: int = FRAME_BACKLOG, drop: bool = True) -> None:
        if backlog < 0:
            raise BadArgumentError(f"the frame backlog must be 0 (inline) or more, got {backlog}")
        self.log = log
        self.backlog = backlog
        self.drop = drop
        self.frames_logged = 0
        self.frames_dropped = 0
        self._ticks: deque[list[Write]] = deque()
        self._raw: deque[QueuedFrame] = deque()  # raw frames waiting, oldest first: the ones that may be dropped
        self._waiting = 0  # frames waiting, raw or encoded
        self._cond = threading.Condition()
        self._closing = self._closed = False
        self._error: BaseException | None = None
        self._error_raised = False
        self._done = threading.Event()  # not Thread.join: on 3.11 a Ctrl-C in join marks a live thread stopped
        if backlog:
            threading.Thread(target=self._run, name="mghdata-log", daemon=True).start()

    @property
    def closed(self) -> bool:
        return self._closed

    def submit(self, writes: list[Write]) -> None:
        """Queue one tick's writes (inline: make them now); raises what the log's thread raised."""
        if self._closing:
            raise RuntimeError(f"{self.log.path}: a write after the log was closed")
        if not self.backlog:
            for write in writes:
                self._make(write)
            return
        frames = [w for w in writes if isinstance(w, QueuedFrame)]
        with self._cond:
            self._raise_error(again=True)
            self._ticks.append(writes)
            self._waiting += len(frames)
            self._raw.extend(f for f in frames if isinstance(f.data, np.ndarray))
            self._cond.notify_all()
            while self._waiting > self.backlog and self._ticks and self._error is None:
                if self.drop and self._raw:
                    self._raw.popleft().data = None
                    self._waiting -= 1
                    self.frames_dropped += 1
                else:
                    self._cond.wait()
            self._raise_error(again=True)

    def close(self) -> None:
        """Make every write submitted, then stop the thread; safe twice.

        A Ctrl-C meanwhile waits for the thread to finish (the backlog is bounded, so that is soon)
        and is raised after, so the writer is never left to two threads at once.
        """
        if self._closed:
            return
        interrupted: KeyboardInterrupt | None = None
        while True:
            try:
                with self._cond:
                    self._closing = True
                    self._cond.notify_all()
                if self.backlog:
                    self._done.wait()
                break
            except KeyboardInterrupt as exc:
                interrupted = exc
        self._closed = True
        self._raise_error()
        if interrupted is not None:
            raise interrupted

    def _raise_error(self, again: bool = False) -> None:
        """The thread's failure, on the caller's thread: at every submit, at close unless raised before."""
        if self._error is not None and (again or not self._error_raised):
            self._error_raised = True
            raise self._error

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    while not self._ticks and not self._closing:
                        self._cond.wait()
                    if not self._ticks:
                        return
                    tick = self._ticks[0]
                for write in tick:
                    if isinstance(write, QueuedFrame):
                        with self._cond:
                            if write.data is None:  # dropped (and counted) while it waited
                                continue
                            if isinstance(write.data, np.ndarray):
                                self._raw.popleft()  # it is the oldest raw frame left: now it cannot be dropped
                        self._make(write)
                        with self._cond:
                            self._waiting -= 1
                            self._cond.notify_all()
                    else:
                        write()
                with self._cond:
                    self._ticks.popleft()
                    self._cond.notify_all()
        except BaseException as exc:  # raised on the control thread, at its next submit or close
            with self._cond:
                self._error = exc
                self._cond.notify_all()
        finally:
            self._done.set()

    def _make(self, write: Write) -> None:
        if isinstance(write, QueuedFrame):
            self.log.write_image(write.timestamp_ns, write.data)
            self.frames_logged += 1
        else:
            write()


class Recorder:
    """Writes one vehicle's flights into one open log, through a ``QueuedLog``; close it to finish the writes."""

    def __init__(self, log: FlightLogWriter, detector: TargetDetector | None = None,
                 backlog: int = FRAME_BACKLOG, drop: bool = True) -> None:
        self.log = log
        self.queue = QueuedLog(log, backlog, drop)
        self.detector = detector or TargetDetector()
        self._latest_label: TargetLabel | None = None  # a tick without a new frame is labelled on the last one

    def observation(self, obs: Observation, episode: int, step: int) -> bool:
        """Label and log one observation, whole; return whether it is a success.

        The label is detected on the frame as logged (decoded from its JPEG), so
        ``dataset relabel`` reproduces every label of a recording exactly; that frame is
        encoded here, the tick's earlier ones on the log's thread.
        """
        writes = self._safety_writes(obs.extras.pop(SAFETY_EVENTS_KEY, []), episode, step)
        for event in obs.extras.pop(MAVLINK_EVENTS_KEY, []):  # an autopilot's modes, arming and STATUSTEXTs
            body = {k: v for k, v in event.items() if k != "time_ns"}
            writes.append(partial(self.log.write_json, TOPIC_EVENTS, event["time_ns"], body, EVENT_SCHEMA))
        for t_ns, access_unit in obs.extras.pop(VIDEO_KEY, []):  # a streaming vehicle's H.264, kept raw
            writes.append(partial(self.log.write_video, t_ns, access_unit))
        if obs.frames:
            *earlier, latest = obs.frames
            jpeg = encode_image(latest.image, quality=self.log.jpeg_quality)
            writes += [QueuedFrame(f.timestamp_ns, f.image) for f in earlier]
            writes.append(QueuedFrame(latest.timestamp_ns, jpeg))
            self._latest_label = self.detector.detect(decode_image(jpeg))
        t = obs.timestamp_ns
        state = {"episode": episode, "step": step, "velocity": obs.state[:3].tolist(),
                 "acceleration": obs.state[3:6].tolist(), "collided": obs.collided}
        if obs.position is not None:
            state["position"] = obs.position.tolist()
        if obs.attitude is not None:
            state["attitude"] = obs.attitude.tolist()
            if obs.position is not None:
                writes.append(partial(self.log.write_pose, t, obs.position.copy(), obs.attitude.copy()))
        if obs.extras:
            state["extras"] = dict(obs.extras)
        writes.append(partial(self.log.write_json, TOPIC_STATE, t, state))
        obs.label = self._latest_label or TargetLabel(False)
        success = bool(goal_reached(obs.label.as_goal(), DESIRED_GOAL))
        writes.append(partial(self.log.write_json, TOPIC_DETECTION, t, {
            "episode": episode, "step": step, "visible": obs.label.visible,
            "center": _f32([obs.label.cx, obs.label.cy]), "size": _f32([obs.label.size])[0],
            "success": success, "reward": float(success), "detector": "aruco"}))
        self.queue.submit(writes)
        return success

    def action(self, t: int, action: np.ndarray, episode: int, step: int) -> None:
        action = np.asarray(action, np.float32)
        self.queue.submit([partial(self.log.write_json, TOPIC_ACTION, t, {
            "episode": episode, "step": step, "names": list(ACTION_NAMES), "values": action.tolist()})])

    def episode_event(self, t: int, episode: int, event: str, **fields: object) -> None:
        self.queue.submit([partial(self.log.write_json, TOPIC_EPISODE, t, {"episode": episode, "event": event,
                                                                          **fields})])

    def safety_events(self, events: list[dict], episode: int, step: int | None = None) -> None:
        """Log the safety guard's events, each at its own time."""
        self.queue.submit(self._safety_writes(events, episode, step))

    def _safety_writes(self, events: list[dict], episode: int, step: int | None) -> list[Write]:
        tick = {"episode": episode} if step is None else {"episode": episode, "step": step}
        return [partial(self.log.write_json, TOPIC_SAFETY_EVENTS, event["time_ns"],
                        {**tick, "event": event["event"], "detail": event["detail"]}) for event in events]

    def close(self) -> None:
        """Finish the queued writes, then note what the queue logged and dropped; safe twice."""
        if self.queue.closed:
            return
        self.queue.close()
        self.log.write_metadata(RECORDER_METADATA, {
            "frames_logged": self.queue.frames_logged, "frames_dropped": self.queue.frames_dropped,
            "frame_backlog": self.queue.backlog})

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
           seed: int | None = None, source: str = "sim", progress: bool = True,
           backlog: int = FRAME_BACKLOG) -> RecordSummary:
    """Fly episodes until the budget is spent; always leaves a finished MCAP at ``path``.

    ``backlog`` frames may wait for the log's thread (0: encode and write on the control thread);
    a vehicle on the clock drops frames beyond it, the simulator on its own time waits (``QueuedLog``).
    """
    summary = RecordSummary(Path(path))
    guard = vehicle if isinstance(vehicle, SafetyGuard) else None
    meta = recording_metadata(vehicle, pilot, source, seed, budget)
    # The signal handlers outlast the log, so a Ctrl-C or SIGTERM while it is being finished cannot break it.
    with (StopRequest() as stop, FlightLogWriter(path, meta) as log,
          Recorder(log, backlog=backlog, drop=vehicle.on_the_clock) as recorder,
          _progress(budget, progress) as bar):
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
    summary.frames_dropped = recorder.queue.frames_dropped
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
