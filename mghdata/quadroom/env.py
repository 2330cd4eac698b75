"""``mghdata/QuadRoom-v0``: the paper's flight task as a goal-conditioned gymnasium env.

Follows the gymnasium-robotics convention: observations are a dict of
``observation`` (``image`` and IMU ``state``), ``achieved_goal`` and
``desired_goal``; the goal is the target's ``[visible, cx, cy, size]`` in the
image; ``step``'s reward is ``compute_reward(achieved, desired, info)``, which
works on batches for HER. The reward is sparse: 1 on success, else 0. An episode
terminates on success or collision and truncates at ``max_steps``.

The achieved goal is the target's exact projection (the simulator knows it);
recorded logs label the same quantity with the ArUco detector, and the tests
check the two agree.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mghdata.quadroom.quad import QuadSpec
from mghdata.quadroom.room import CameraSpec
from mghdata.quadroom.target import DESIRED_GOAL, goal_reached, sparse_reward
from mghdata.vehicles.sim import SimConfig, SimQuad


class QuadRoomEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, image_size: int = 64, max_steps: int = 100, yaw_control: bool = False,
                 render_mode: str | None = None, render_size: tuple[int, int] = (320, 240),
                 wind_speed: float = 0.0, wind_gust: float = 0.0, command_latency: float | None = None) -> None:
        quad = replace(QuadSpec(), wind_speed=wind_speed, wind_gust=wind_gust)
        if command_latency is not None:
            quad = replace(quad, command_latency=command_latency)
        self.sim = SimQuad(SimConfig(quad=quad, camera=CameraSpec(image_size, image_size), camera_fps=5.0))
        self.max_steps = max_steps
        self.yaw_control = yaw_control
        self.render_mode = render_mode
        self._render_camera = CameraSpec(*render_size)
        n_actions = 4 if yaw_control else 3
        self.action_space = spaces.Box(-1.0, 1.0, (n_actions,), np.float32)
        self.observation_space = spaces.Dict({
            "observation": spaces.Dict({
                "image": spaces.Box(0, 255, (image_size, image_size, 3), np.uint8),
                "state": spaces.Box(-np.inf, np.inf, (6,), np.float32),
            }),
            "achieved_goal": spaces.Box(0.0, 1.0, (4,), np.float32),
            "desired_goal": spaces.Box(0.0, 1.0, (4,), np.float32),
        })
        self._steps = 0

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Sparse success reward; batched over leading axes."""
        return sparse_reward(achieved_goal, desired_goal)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        collided = np.asarray(info["collision"]) if isinstance(info, dict) else np.array(
            [i["collision"] for i in info])
        return goal_reached(achieved_goal, desired_goal) | collided

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> bool:
        return self._steps >= self.max_steps

    def _obs(self, observation) -> dict:
        return {
            "observation": {"image": observation.image, "state": observation.state.astype(np.float32)},
            "achieved_goal": np.clip(self.sim.target_goal(), 0.0, 1.0).astype(np.float32),
            "desired_goal": DESIRED_GOAL.copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(2**31)) if seed is None else seed
        self._steps = 0
        obs = self._obs(self.sim.start_episode(episode_seed))
        return obs, {"is_success": False, "collision": False, "position": self.sim.dynamics.position.copy()}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        self.sim.command(action if self.yaw_control else np.append(action, 0.0))
        observation = self.sim.observe()
        self._steps += 1
        obs = self._obs(observation)
        info = {"collision": observation.collided, "position": observation.position}
        info["is_success"] = bool(goal_reached(obs["achieved_goal"], obs["desired_goal"]))
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        terminated = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info))
        truncated = bool(self.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        d = self.sim.dynamics
        return self.sim.renderer.render(self._render_camera, d.position, d.rotation())
