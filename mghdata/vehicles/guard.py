"""The safety guard: a ``Vehicle`` around any vehicle that keeps it in the room and under control.

Real and emulated aircraft fly through it, so a stalled pilot, a runaway policy or
a flat battery ends in a hover or a landing instead of a wall. It acts only at the
two moments the ``Vehicle`` seam gives it, ``command()`` and ``observe()``:

- **limits** (each ``command``): every axis is clamped to ``max_action``; while the
  vehicle reports a speed over ``max_speed_mps``, an axis that pushes along its
  velocity is zeroed (axes that brake are kept); a command sooner than
  ``1 / max_command_rate_hz`` after the last one sent is held and sent at the next
  call once the interval has passed, a newer command replacing it (coalescing);
- **watchdog** (each ``observe``): no fresh command for ``watchdog_s`` -> hover;
- **geofence** (each observation with a position): outside the box -> hover, land,
  and refuse motion commands until the next ``start_episode``;
- **battery floor**: ``Observation.extras["battery_pct"]`` (percent; a real vehicle
  fills it in) below ``battery_floor_pct`` -> land, and ground the vehicle;
- **emergency_land()** (the keyboard's L key, Ctrl-C): land now, and ground it.

A grounded vehicle takes off no more: ``start_episode`` raises. Every trigger is an
event ``{"event", "time_ns", "detail"}`` (``time_ns`` on the vehicle's clock, the
log's); the events since the last tick ride on the next observation as
``extras["safety_events"]`` and the recorder logs them on ``/safety/events``. A
limit is an event when it starts acting, not on every tick it acts.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from mghdata.errors import BadArgumentError, VehicleError
from mghdata.quadroom.room import RoomSpec
from mghdata.vehicles.base import Observation, RealVehicle, Vehicle

BATTERY_KEY = "battery_pct"
"""``Observation.extras`` key of the battery charge in percent, for vehicles that report one."""
SAFETY_EVENTS_KEY = "safety_events"
"""``Observation.extras`` key of the guard's events since the last tick."""
_GROUNDING = ("battery", "emergency_land")  # after these the vehicle must not take off again

# Each translational action axis and the body-frame (FLU) velocity component it drives, with its sign:
# roll right is -y, pitch forward +x, throttle up +z. Yaw moves nothing.
_AXIS_VELOCITY = ((0, 1, -1.0), (1, 0, 1.0), (2, 2, 1.0))


def room_fence(room: RoomSpec | None = None, margin_m: float = 0.3) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The room's box less ``margin_m`` on every side: its (min, max) ENU corners in metres."""
    room = room or RoomSpec()
    low = (margin_m, -room.width / 2 + margin_m, margin_m)
    high = (room.length - margin_m, room.width / 2 - margin_m, room.height - margin_m)
    return tuple(round(v, 6) for v in low), tuple(round(v, 6) for v in high)


_FENCE = room_fence()


@dataclass(frozen=True)
class SafetyConfig:
    """What the guard allows. Defaults: the QuadRoom (3 m x 5 m x 2.5 m) less 0.3 m, indoor speeds."""

    fence_min: tuple[float, float, float] = _FENCE[0]
    """Geofence box, lowest ENU corner, metres (``room_fence`` makes one for another room)."""
    fence_max: tuple[float, float, float] = _FENCE[1]
    """Geofence box, highest ENU corner, metres."""
    watchdog_s: float = 0.5
    """Seconds without a fresh command before the guard hovers."""
    battery_floor_pct: float = 20.0
    """Land below this charge, percent (read from ``extras["battery_pct"]``)."""
    max_speed_mps: float = 2.0
    """Body-frame speed, m/s, above which the axes that would go faster are zeroed."""
    max_command_rate_hz: float = 20.0
    """Commands sent to the vehicle per second at most."""
    max_action: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    """Largest magnitude of each normalised axis: roll, pitch, throttle, yaw."""

    def __post_init__(self) -> None:
        if len(self.fence_min) != 3 or len(self.fence_max) != 3 or not all(
                lo < hi for lo, hi in zip(self.fence_min, self.fence_max)):
            raise BadArgumentError(f"geofence {self.fence_min}..{self.fence_max} is not a box (min < max on x, y, z)")
        if len(self.max_action) != 4 or not all(0 <= a <= 1 for a in self.max_action):
            raise BadArgumentError(f"max_action {self.max_action} must be four magnitudes in [0, 1]")
        for name in ("watchdog_s", "max_speed_mps", "max_command_rate_hz"):
            if getattr(self, name) <= 0:
                raise BadArgumentError(f"safety {name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.battery_floor_pct <= 100:
            raise BadArgumentError(f"battery floor {self.battery_floor_pct} % must be in [0, 100]")


class SafetyGuard(Vehicle):
    """Wraps ``vehicle`` and enforces ``config`` (see the module docstring).

    ``clock`` gives monotonic seconds for the watchdog and the rate limit; ``None``
    uses the vehicle's own clock (its newest observation's time), which a simulator
    running faster than real time needs so that its flights stay deterministic.
    ``landed_by`` names the trigger that landed the vehicle this episode (None while
    it flies); ``grounded_by`` the one that grounded it for good.
    """

    def __init__(self, vehicle: Vehicle, config: SafetyConfig | None = None,
                 clock: Callable[[], float] | None = time.monotonic) -> None:
        self.vehicle = vehicle
        self.config = config or SafetyConfig()
        self.name, self.control_rate_hz = vehicle.name, vehicle.control_rate_hz
        self.on_the_clock = vehicle.on_the_clock
        self._clock = clock or (lambda: self._now_ns / 1e9)
        self._now_ns = 0
        self._events: list[dict] = []
        self.grounded_by: str | None = None
        self._new_episode()

    def _new_episode(self) -> None:
        self.landed_by: str | None = None
        self._velocity = np.zeros(3)
        self._last_command = self._clock()
        self._last_sent = -np.inf
        self._held: np.ndarray | None = None
        self._lapsed = False
        self._acting: set[str] = set()

    def start_episode(self, seed: int | None = None) -> Observation:
        if self.grounded_by is not None:
            raise VehicleError(f"the safety guard grounded the vehicle ({self.grounded_by}); it takes off no more")
        obs = self.vehicle.start_episode(seed)
        self._now_ns = obs.timestamp_ns
        self._new_episode()  # after the take-off, which may take seconds on a real vehicle
        return self._checked(obs)

    def command(self, action: np.ndarray) -> None:
        """Limit and forward a command; refused (not forwarded) once the guard has landed the vehicle."""
        if self.landed_by is not None:
            return
        self._last_command, self._lapsed = self._clock(), False
        action = np.asarray(action, dtype=float)
        limit = np.asarray(self.config.max_action[:action.shape[-1]])
        limited = np.clip(action, -limit, limit)
        self._limit("action_limit", not np.array_equal(limited, action), requested=action.tolist(),
                    max_action=list(self.config.max_action))
        speed = float(np.linalg.norm(self._velocity))
        fast = speed > self.config.max_speed_mps
        if fast:
            for axis, index, sign in _AXIS_VELOCITY:
                if sign * limited[axis] * self._velocity[index] > 0:
                    limited[axis] = 0.0
        self._limit("speed_limit", fast, speed_mps=speed, max_speed_mps=self.config.max_speed_mps)
        self._held = limited
        self._send_held()
        self._limit("rate_limit", self._held is not None, max_command_rate_hz=self.config.max_command_rate_hz)

    def observe(self) -> Observation:
        if self.landed_by is None:
            self._send_held()
            idle = self._clock() - self._last_command
            if idle > self.config.watchdog_s and not self._lapsed:
                self._lapsed = True
                self._event("watchdog", idle_s=idle, watchdog_s=self.config.watchdog_s, response="hover")
                self._held = None
                self.vehicle.command(np.zeros(4))
        obs = self.vehicle.observe()
        self._now_ns = obs.timestamp_ns
        return self._checked(obs)

    def end_episode(self) -> None:
        if self.landed_by is None:
            self.vehicle.end_episode()

    def emergency_land(self, reason: str = "operator") -> None:
        """Land now and ground the vehicle (the keyboard's emergency key, Ctrl-C).

        Its event comes with the next observation; with none to come, ``take_events()`` has it.
        """
        self._land("emergency_land", reason=reason)

    def take_events(self) -> list[dict]:
        """The events since the last call (``observe`` attaches them to its observation)."""
        events, self._events = self._events, []
        return events

    def close(self) -> None:
        self.vehicle.close()

    def describe(self) -> dict:
        return {**self.vehicle.describe(), "safety": asdict(self.config)}

    def _send_held(self) -> None:
        now = self._clock()
        # A nanosecond of slack, so that one command per tick at exactly the maximum rate passes.
        if self._held is not None and now - self._last_sent >= 1 / self.config.max_command_rate_hz - 1e-9:
            self.vehicle.command(self._held)
            self._held, self._last_sent = None, now

    def _checked(self, obs: Observation) -> Observation:
        """Apply the geofence and the battery floor to an observation and attach the events so far."""
        self._velocity = np.asarray(obs.state[:3], dtype=float)
        if self.landed_by is None:
            battery = obs.extras.get(BATTERY_KEY)
            low, high = np.asarray(self.config.fence_min), np.asarray(self.config.fence_max)
            if obs.position is not None and (np.any(obs.position < low) or np.any(obs.position > high)):
                self._land("geofence", position=np.asarray(obs.position).tolist(), fence_min=low.tolist(),
                           fence_max=high.tolist())
            elif battery is not None and battery < self.config.battery_floor_pct:
                self._land("battery", battery_pct=float(battery), floor_pct=self.config.battery_floor_pct)
        events = self.take_events()
        if events:
            obs.extras[SAFETY_EVENTS_KEY] = events
        return obs

    def _land(self, kind: str, **detail: object) -> None:
        """Stop and hover, then land (a real vehicle's ``land()``; the simulator's ``end_episode()``)."""
        self._event(kind, **detail, response="land")
        self._held = None
        self.vehicle.command(np.zeros(4))
        self.vehicle.land() if isinstance(self.vehicle, RealVehicle) else self.vehicle.end_episode()
        self.landed_by = kind
        if kind in _GROUNDING:
            self.grounded_by = kind

    def _limit(self, kind: str, acting: bool, **detail: object) -> None:
        """An event when a limit starts acting; none while it goes on acting."""
        if acting and kind not in self._acting:
            self._event(kind, **detail, response="limit")
        (self._acting.add if acting else self._acting.discard)(kind)

    def _event(self, kind: str, **detail: object) -> None:
        self._events.append({"event": kind, "time_ns": self._now_ns, "detail": detail})


def guarded(vehicle: Vehicle, config: SafetyConfig | None = None) -> SafetyGuard:
    """``vehicle`` behind a safety guard, on the simulator's clock where it runs faster than real time."""
    return SafetyGuard(vehicle, config, clock=time.monotonic if vehicle.on_the_clock else None)
