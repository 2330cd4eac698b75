"""Pilots map an observation to a normalised ``[roll, pitch, throttle, yaw]`` action.

The scripted expert plays the paper's human pilot (§5.2.3): it servoes on the
target detection it sees, mostly well, with a personal gain and hand tremor per
episode, reaction delay, and now and then a lapse that costs the flight. It uses
only what a person at the screen has (the camera's target label and the IMU), so
it flies a real Tello as readily as the simulator.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.quadroom.target import TargetLabel
from mghdata.vehicles.base import Observation


class Pilot(ABC):
    name = "pilot"

    def reset(self, seed: int | None = None) -> None:
        """Begin an episode."""

    @abstractmethod
    def act(self, obs: Observation) -> np.ndarray:
        """The action for this tick."""

    def close(self) -> None:
        """Give back whatever the pilot holds (a terminal, a device)."""


class RandomPilot(Pilot):
    """Uniform random sticks: the floor every learned policy must beat."""

    name = "random"

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: Observation) -> np.ndarray:
        return np.append(self.rng.uniform(-1, 1, 3), 0.0)


class ExpertPilot(Pilot):
    """A visual-servo pilot with human imperfections (see the module docstring)."""

    name = "expert"

    def __init__(self, lapse_rate: float = 0.012, sloppy_rate: float = 0.12) -> None:
        self.lapse_rate = lapse_rate
        self.sloppy_rate = sloppy_rate
        self.rng = np.random.default_rng()
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        rng = self.rng
        sloppy = rng.random() < self.sloppy_rate
        self.gain = rng.uniform(0.7, 1.3)
        self.tremor = rng.uniform(0.03, 0.1) * (3.0 if sloppy else 1.0)
        self.aim_size = rng.uniform(0.86, 0.93)
        self.cruise = rng.uniform(0.35, 0.6)
        self.noise = np.zeros(3)
        self.lapse_steps = 0
        self.lapse_action = np.zeros(3)
        self.previous_label = TargetLabel(False)
        self.last_seen = TargetLabel(False)

    def act(self, obs: Observation) -> np.ndarray:
        rng = self.rng
        # Reaction delay: a person often acts on what the screen showed a moment ago.
        label = obs.label or TargetLabel(False)
        seen, self.previous_label = (self.previous_label if rng.random() < 0.3 else label), label
        if self.lapse_steps == 0 and rng.random() < self.lapse_rate:
            self.lapse_steps = int(rng.integers(2, 7))
            self.lapse_action = rng.uniform(-0.8, 0.8, 3)
        if self.lapse_steps > 0:
            self.lapse_steps -= 1
            return np.append(self.lapse_action, 0.0)
        v = obs.state[:3]
        if seen.visible:
            self.last_seen = seen
            ex, ey = seen.cx - 0.5, seen.cy - 0.5
            roll = self.gain * 2.0 * ex + 0.35 * v[1]
            throttle = -self.gain * 2.0 * ey - 0.35 * v[2]
            approach = np.clip(1.8 * (self.aim_size - seen.size) / self.aim_size, -0.4, self.cruise)
            pitch = approach * max(0.0, 1.0 - 3.0 * max(abs(ex), abs(ey))) - 0.25 * v[0]
        elif self.last_seen.visible and self.last_seen.size > 0.6:
            roll, pitch, throttle = 0.0, -0.3, 0.0  # overshot: back off until it is in view
        else:
            roll, pitch, throttle = 0.0, -0.15, 0.0
        # Hand tremor: Ornstein-Uhlenbeck noise on the sticks.
        self.noise = 0.7 * self.noise + rng.normal(0, self.tremor, 3)
        action = np.clip(np.array([roll, pitch, throttle]) + self.noise, -1, 1)
        return np.append(action, 0.0)


class KeyboardPilot(Pilot):
    """A person at a terminal: W/S pitch, A/D roll, R/F throttle, Q/E yaw, space hovers, L lands.

    Terminals report key presses but not releases, so a press holds its stick for
    ``hold`` seconds; pressing again keeps it held. Ctrl-C stops the recording. L is
    the emergency key: it calls ``on_emergency`` (a safety guard's ``emergency_land``)
    and hovers.
    """

    name = "keyboard"
    KEYS = {"w": (1, 1), "s": (1, -1), "d": (0, 1), "a": (0, -1),
            "r": (2, 1), "f": (2, -1), "e": (3, 1), "q": (3, -1)}
    EMERGENCY_KEY = "l"

    def __init__(self, fd: int | None = None, level: float = 0.5, hold: float = 0.4,
                 on_emergency: Callable[[], object] | None = None) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.level, self.hold = level, hold
        self.on_emergency = on_emergency
        self._saved = None
        if os.isatty(self.fd):
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        elif fd is None:
            raise BadArgumentError("the keyboard pilot needs a terminal on stdin")
        self._until = np.zeros(4)
        self._sticks = np.zeros(4)

    def _read_keys(self) -> str:
        keys = []
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            keys.append(chunk.decode(errors="ignore"))
        return "".join(keys).lower()

    def act(self, obs: Observation) -> np.ndarray:
        now = time.monotonic()
        for key in self._read_keys():
            if key == " ":
                self._until[:] = 0
            elif key == self.EMERGENCY_KEY:
                self._until[:] = 0
                if self.on_emergency is not None:
                    self.on_emergency()
            elif key in self.KEYS:
                axis, sign = self.KEYS[key]
                self._sticks[axis] = sign * self.level
                self._until[axis] = now + self.hold
        return np.where(self._until > now, self._sticks, 0.0)

    def close(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None


def make_pilot(spec: str) -> Pilot:
    """``expert``, ``random`` or ``keyboard``."""
    pilots = {"expert": ExpertPilot, "random": RandomPilot, "keyboard": KeyboardPilot}
    if spec not in pilots:
        raise BadArgumentError(f"unknown pilot {spec!r}; choose one of {', '.join(pilots)}")
    return pilots[spec]()
