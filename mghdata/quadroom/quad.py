"""A Tello/RMTT-like quadcopter: velocity response to ``rc`` stick commands with lag.

The Tello flies ``rc a b c d`` as velocity set-points held by its optical-flow
loop, so the model is a first-order lag from the commanded body velocity to the
world velocity, integrated in closed form (exact for any step length, so the
camera can sample it at 30 fps and the control loop at 5 Hz from one state).
Tilt follows the acceleration (``roll, pitch = atan(a / g)``) and moves the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mghdata.quadroom.room import rotation_from_rpy

GRAVITY = 9.81
_YAW_SUBSTEP = 0.02


@dataclass(frozen=True)
class QuadSpec:
    """Dynamics and sensor parameters (Tello-like; the paper's RMTT is ~80 g, max 8 m/s)."""

    max_horizontal_speed: float = 1.5
    """m/s at full stick; indoor speed. The airframe's limit is 8 m/s."""
    max_vertical_speed: float = 1.0
    max_yaw_rate: float = np.radians(90.0)
    velocity_time_constant: float = 0.35
    """Seconds for the velocity to close 63 % of a step in command."""
    command_latency: float = 0.05
    """Seconds from a command to its effect (Wi-Fi and flight controller)."""
    radius: float = 0.1
    """Collision radius of the airframe, metres."""
    imu_velocity_noise: float = 0.02
    imu_acceleration_noise: float = 0.05
    wind_speed: float = 0.0
    """Mean wind (m/s) along a random horizontal direction per episode; 0 disables."""
    wind_gust: float = 0.0
    """Standard deviation (m/s) of the gusting part of the wind."""

    def __post_init__(self) -> None:
        if not 0 < self.max_horizontal_speed <= 8.0:
            raise ValueError("max_horizontal_speed must be in (0, 8] m/s")


class QuadDynamics:
    """The airframe's state and its exact propagation under a held command."""

    def __init__(self, spec: QuadSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)
        self.yaw = 0.0
        self.command = np.zeros(4)  # roll, pitch, throttle, yaw in [-1, 1]
        self.wind = np.zeros(3)
        self._wind_mean = np.zeros(3)

    def reset(self, position: np.ndarray, yaw: float) -> None:
        self.position = np.asarray(position, float).copy()
        self.velocity[:] = 0
        self.acceleration[:] = 0
        self.yaw = float(yaw)
        self.command[:] = 0
        heading = self.rng.uniform(0, 2 * np.pi)
        self._wind_mean = self.spec.wind_speed * np.array([np.cos(heading), np.sin(heading), 0.0])
        self.wind = self._wind_mean.copy()

    def _commanded_velocity(self) -> np.ndarray:
        roll, pitch, throttle, _ = self.command
        s = self.spec
        body = np.array([pitch * s.max_horizontal_speed, -roll * s.max_horizontal_speed,
                         throttle * s.max_vertical_speed])
        c, si = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([c * body[0] - si * body[1], si * body[0] + c * body[1], body[2]]) + self.wind

    def advance(self, dt: float) -> None:
        """Propagate ``dt`` seconds under the current command.

        Exact in closed form while the heading holds; a yawing command turns the
        velocity set-point with it, so then the step is cut into pieces of at most 20 ms.
        """
        if dt <= 0:
            return
        pieces = int(np.ceil(dt / _YAW_SUBSTEP)) if self.command[3] != 0 else 1
        for _ in range(pieces):
            self._advance_held_heading(dt / pieces)

    def _advance_held_heading(self, dt: float) -> None:
        tau = self.spec.velocity_time_constant
        target = self._commanded_velocity()
        decay = np.exp(-dt / tau)
        gap = self.velocity - target
        self.position = self.position + target * dt + gap * tau * (1 - decay)
        self.velocity = target + gap * decay
        self.acceleration = -gap * decay / tau
        self.yaw = float(self.yaw - self.command[3] * self.spec.max_yaw_rate * dt)
        if self.spec.wind_gust > 0:
            # Ornstein-Uhlenbeck gusts with a 1 s correlation time.
            keep = np.exp(-dt)
            noise = self.rng.normal(0, self.spec.wind_gust * np.sqrt(1 - keep**2), 3) * [1, 1, 0.3]
            self.wind = self._wind_mean + (self.wind - self._wind_mean) * keep + noise

    def attitude(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad, FLU body in ENU): the tilt that produces the acceleration."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        forward = c * self.acceleration[0] + s * self.acceleration[1]
        left = -s * self.acceleration[0] + c * self.acceleration[1]
        return float(np.arctan2(-left, GRAVITY)), float(np.arctan2(forward, GRAVITY)), self.yaw

    def rotation(self) -> np.ndarray:
        return rotation_from_rpy(*self.attitude())

    def imu(self) -> np.ndarray:
        """Measured body-frame velocity (3) and acceleration (3), with sensor noise."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        to_body = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        s_ = self.spec
        vel = to_body @ self.velocity + self.rng.normal(0, s_.imu_velocity_noise, 3)
        acc = to_body @ self.acceleration + self.rng.normal(0, s_.imu_acceleration_noise, 3)
        return np.concatenate([vel, acc]).astype(np.float32)
