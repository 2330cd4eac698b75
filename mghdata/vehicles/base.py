"""The ``Vehicle`` seam: what the recorder, pilots and envs need from any aircraft.

The simulator, the Tello and a MAVLink autopilot all implement it, so a trained
policy flies any of them through the same recorder and its flights are logs too.
Actions are normalised ``roll, pitch, throttle, yaw`` in [-1, 1] with the
semantics of the Tello ``rc a b c d`` command (right, forward, up, clockwise).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from mghdata.errors import VehicleError
from mghdata.quadroom.target import TargetLabel

log = logging.getLogger(__name__)

ACTION_NAMES = ("roll", "pitch", "throttle", "yaw")
VIDEO_KEY = "video_access_units"
"""``Observation.extras`` key of a streaming camera's raw H.264 access units since the last tick:
``[(time_ns, bytes)]``; the recorder logs them as they are, without re-encoding."""
MAVLINK_EVENTS_KEY = "mavlink_events"
"""``Observation.extras`` key of an autopilot's ``mghdata.MavlinkEvent`` dicts since the last tick (modes, arming,
STATUSTEXT), each with its ``time_ns``; the recorder logs them on ``/mavlink/events``."""
STATE_NAMES = ("vx", "vy", "vz", "ax", "ay", "az")


@dataclass
class CameraFrame:
    timestamp_ns: int
    image: np.ndarray  # RGB uint8, H x W x 3


@dataclass
class Observation:
    """One control tick: the camera frames since the last tick and the telemetry now."""

    timestamp_ns: int
    frames: list[CameraFrame]
    state: np.ndarray
    """IMU body-frame (FLU) velocity m/s and acceleration m/s², float32 [6]."""
    position: np.ndarray | None = None
    """World ENU position where the vehicle knows it (the simulator, an autopilot)."""
    attitude: np.ndarray | None = None
    """Roll, pitch, yaw in radians where known."""
    collided: bool = False
    label: TargetLabel | None = None
    """The target detection on the latest frame, filled in by the recorder."""
    extras: dict = field(default_factory=dict)

    @property
    def image(self) -> np.ndarray | None:
        return self.frames[-1].image if self.frames else None


class Vehicle(ABC):
    """An aircraft that can be flown one control tick at a time."""

    name: str = "vehicle"
    control_rate_hz: float = 5.0
    on_the_clock: bool = True
    """Whether the vehicle keeps wall time (a real aircraft, a paced simulator): a guard then times its
    watchdog by the clock, and a recorder behind on such a tick drops frames rather than wait."""

    @abstractmethod
    def start_episode(self, seed: int | None = None) -> Observation:
        """Take off (or reset) to a start pose and return the first observation."""

    @abstractmethod
    def command(self, action: np.ndarray) -> None:
        """Send a normalised ``[roll, pitch, throttle, yaw]`` command."""

    @abstractmethod
    def observe(self) -> Observation:
        """Wait for the next control tick and return what happened since the last one."""

    def end_episode(self) -> None:
        """Stop moving at the end of an episode (hover, or land)."""
        self.command(np.zeros(4))

    def close(self) -> None:
        """Release the link; safe to call twice."""

    def describe(self) -> dict:
        """Facts for the recording's metadata."""
        return {"vehicle": self.name, "control_rate_hz": self.control_rate_hz}

    def __enter__(self) -> Vehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RealVehicle(Vehicle):
    """A vehicle that really flies (a Tello, an autopilot): it lands, and closing it while in the air lands it
    first, whatever else fails, before its link is let go."""

    flying: bool = False
    _closed: bool = False

    @abstractmethod
    def land(self) -> None:
        """Stop, land and wait until down (briefly on a lost link)."""

    @abstractmethod
    def _release(self) -> None:
        """Stop the link's threads and close its sockets."""

    def close(self) -> None:
        """Land if flying (a failed landing is logged: the link is gone), then release the link; safe twice."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.flying:
                try:
                    self.land()
                except VehicleError as exc:
                    log.warning("%s: landing on close failed: %s", self.name, exc)
        finally:
            self._release()
