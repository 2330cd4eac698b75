"""The simulated quadcopter as a ``Vehicle``: QuadRoom dynamics plus the rendered camera."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from mghdata.quadroom.quad import QuadDynamics, QuadSpec
from mghdata.quadroom.room import CameraSpec, RoomRenderer, RoomSpec
from mghdata.vehicles.base import CameraFrame, Observation, Vehicle

_NS = 1_000_000_000


@dataclass(frozen=True)
class StartPoses:
    """Where episodes begin: uniform boxes, like a pilot's varied take-off spots."""

    x: tuple[float, float] = (0.4, 1.6)
    y: tuple[float, float] = (-0.9, 0.9)
    z: tuple[float, float] = (0.7, 1.8)
    yaw_deg: tuple[float, float] = (-12.0, 12.0)

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        pos = np.array([rng.uniform(*self.x), rng.uniform(*self.y), rng.uniform(*self.z)])
        return pos, float(np.radians(rng.uniform(*self.yaw_deg)))


@dataclass(frozen=True)
class SimConfig:
    room: RoomSpec = field(default_factory=RoomSpec)
    quad: QuadSpec = field(default_factory=QuadSpec)
    camera: CameraSpec = field(default_factory=lambda: CameraSpec(320, 240))
    camera_fps: float = 15.0
    control_rate_hz: float = 5.0
    start: StartPoses = field(default_factory=StartPoses)
    realtime: bool = False
    """Pace the simulation to the wall clock (for a person at the sticks); otherwise as fast as it goes."""

    def __post_init__(self) -> None:
        ratio = self.camera_fps / self.control_rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"camera fps {self.camera_fps} must be a whole multiple of the control rate "
                f"{self.control_rate_hz} Hz")


class SimQuad(Vehicle):
    """A quadcopter in the QuadRoom; deterministic for a seed."""

    name = "sim-quadroom"

    def __init__(self, config: SimConfig = SimConfig(), renderer: RoomRenderer | None = None) -> None:
        self.config = config
        self.control_rate_hz = config.control_rate_hz
        self.on_the_clock = config.realtime
        self.renderer = renderer or RoomRenderer(config.room)
        self.rng = np.random.default_rng()
        self.dynamics = QuadDynamics(config.quad, self.rng)
        self._tick_ns = round(_NS / config.control_rate_hz)
        self._frames_per_tick = round(config.camera_fps / config.control_rate_hz)
        self._now_ns = _NS  # log times start at 1 s of simulated time
        self._pending: tuple[int, np.ndarray] | None = None
        self._wall_anchor = (time.perf_counter(), self._now_ns)

    def start_episode(self, seed: int | None = None) -> Observation:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.dynamics.rng = self.rng
        position, yaw = self.config.start.sample(self.rng)
        self.dynamics.reset(position, yaw)
        self._pending = None
        self._now_ns += self._tick_ns
        self._wall_anchor = (time.perf_counter(), self._now_ns)
        return self._observation([self._frame()])

    def command(self, action: np.ndarray) -> None:
        action = np.clip(np.asarray(action, dtype=float), -1, 1)
        if action.shape == (3,):
            action = np.append(action, 0.0)
        latency_ns = round(self.config.quad.command_latency * _NS)
        self._pending = (self._now_ns + latency_ns, action)

    def observe(self) -> Observation:
        if self.config.realtime:
            wall0, sim0 = self._wall_anchor
            time.sleep(max(0.0, (self._now_ns + self._tick_ns - sim0) / _NS - (time.perf_counter() - wall0)))
        frames = []
        tick_start, step_ns = self._now_ns, self._tick_ns // self._frames_per_tick
        for j in range(1, self._frames_per_tick + 1):
            self._advance_to(tick_start + (self._tick_ns if j == self._frames_per_tick else j * step_ns))
            frames.append(self._frame())
        return self._observation(frames)

    def _advance_to(self, until_ns: int) -> None:
        now = self._now_ns
        if self._pending is not None and self._pending[0] <= until_ns:
            activate, action = self._pending
            self.dynamics.advance((activate - now) / _NS)
            self.dynamics.command = action
            self._pending = None
            now = activate
        self.dynamics.advance((until_ns - now) / _NS)
        self._now_ns = until_ns

    def _frame(self) -> CameraFrame:
        d = self.dynamics
        image = self.renderer.render(self.config.camera, d.position, d.rotation())
        return CameraFrame(self._now_ns, image)

    def _observation(self, frames: list[CameraFrame]) -> Observation:
        d = self.dynamics
        return Observation(
            timestamp_ns=self._now_ns,
            frames=frames,
            state=d.imu(),
            position=d.position.copy(),
            attitude=np.array(d.attitude()),
            collided=self.collided(),
        )

    def collided(self) -> bool:
        """True when the airframe touches a wall, the floor or the ceiling."""
        room, r, p = self.config.room, self.config.quad.radius, self.dynamics.position
        return bool(
            p[0] < r or p[0] > room.length - r or abs(p[1]) > room.width / 2 - r
            or p[2] < r or p[2] > room.height - r)

    def target_goal(self) -> np.ndarray:
        """Ground-truth achieved goal of the current pose (for the gymnasium env)."""
        d = self.dynamics
        return self.renderer.project_target(self.config.camera, d.position, d.rotation())

    def describe(self) -> dict:
        info = super().describe()
        info.update(camera_fps=self.config.camera_fps, sim=asdict(self.config))
        return info
