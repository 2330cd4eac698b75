"""One loader for every train stage: a LeRobot dataset as in-memory transitions.

A transition is ``(s, a, r, s', done, goal)``: frame ``k`` of an episode and its
next frame ``k + 1``. Frames are stored once; transitions index into them, so a
10K-sample dataset of 64x64 images takes ~125 MB, not twice that.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mghdata.errors import BadInputError
from mghdata.lerobot.bridge import IMAGE_KEY
from mghdata.lerobot.folder import LeRobotFolder

_REQUIRED = (IMAGE_KEY, "observation.state", "action", "next.reward", "next.done")


@dataclass
class Transitions:
    """Frames of a dataset and the (frame, next frame) pairs that make its transitions."""

    images: np.ndarray  # (F, H, W, 3) uint8
    states: np.ndarray  # (F, 6) float32
    actions: np.ndarray  # (F, A) float32; the action taken at each frame
    achieved_goals: np.ndarray  # (F, 4) float32
    desired_goals: np.ndarray  # (F, 4) float32
    frame_rewards: np.ndarray  # (F,) next.reward of each frame
    frame_dones: np.ndarray  # (F,) next.done of each frame
    episode_index: np.ndarray  # (F,) int64
    index: np.ndarray  # (N,) frame of each transition's s
    next_index: np.ndarray  # (N,) frame of each transition's s'

    def __len__(self) -> int:
        return len(self.index)

    @property
    def rewards(self) -> np.ndarray:
        return self.frame_rewards[self.index]

    @property
    def dones(self) -> np.ndarray:
        return self.frame_dones[self.index]

    def previous_actions(self, frames: np.ndarray) -> np.ndarray:
        """The action taken at the frame before each of ``frames``; zeros at an episode's first frame."""
        frames = np.asarray(frames)
        before = np.maximum(frames - 1, 0)
        same = (frames > 0) & (self.episode_index[before] == self.episode_index[frames])
        return np.where(same[:, None], self.actions[before], 0.0).astype(np.float32)

    def batch(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Transitions ``rows`` as arrays: obs, next obs, action (and the one before), reward, done and goals."""
        i, j = self.index[rows], self.next_index[rows]
        return {
            "image": self.images[i], "state": self.states[i], "action": self.actions[i],
            "previous_action": self.previous_actions(i),
            "reward": self.frame_rewards[i], "done": self.frame_dones[i],
            "next_image": self.images[j], "next_state": self.states[j],
            "achieved_goal": self.achieved_goals[i], "next_achieved_goal": self.achieved_goals[j],
            "desired_goal": self.desired_goals[i],
        }

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return self.batch(rng.integers(0, len(self), batch_size))

    def with_episode(self, images: np.ndarray, states: np.ndarray, actions: np.ndarray, achieved_goals: np.ndarray,
                     desired_goals: np.ndarray, rewards: np.ndarray, dones: np.ndarray) -> Transitions:
        """These transitions plus one more episode of F frames (a flight collected while training)."""
        n, offset = len(images), len(self.images)
        episode = int(self.episode_index.max()) + 1 if len(self.episode_index) else 0
        actions = np.asarray(actions, np.float32)
        if actions.shape[1] < self.actions.shape[1]:  # a 3-axis policy logged into 4-axis (yaw) data
            actions = np.pad(actions, ((0, 0), (0, self.actions.shape[1] - actions.shape[1])))
        cat = np.concatenate
        return Transitions(
            cat([self.images, images]), cat([self.states, np.asarray(states, np.float32)]),
            cat([self.actions, actions]), cat([self.achieved_goals, achieved_goals]),
            cat([self.desired_goals, desired_goals]), cat([self.frame_rewards, np.asarray(rewards, np.float32)]),
            cat([self.frame_dones, np.asarray(dones, bool)]),
            cat([self.episode_index, np.full(n, episode, np.int64)]),
            cat([self.index, offset + np.arange(n - 1)]), cat([self.next_index, offset + np.arange(1, n)]))


def load_transitions(root: str | Path, episodes: list[int] | None = None) -> Transitions:
    """Load a QuadRoom-style LeRobot dataset into memory as transitions."""
    folder = LeRobotFolder(root)
    missing = [k for k in _REQUIRED if k not in folder.features]
    if missing:
        raise BadInputError(f"lacks the feature(s) {', '.join(missing)} a transition needs", folder.root)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("img", "st", "act", "ag", "dg", "rew", "done", "ep")}
    index, next_index = [], []
    offset = 0
    for episode in folder.iter_episodes(episodes):
        n = len(episode)
        a = episode.arrays
        parts["img"].append(np.stack(episode.images[IMAGE_KEY]))
        parts["st"].append(a["observation.state"].astype(np.float32))
        parts["act"].append(a["action"].astype(np.float32))
        zeros = np.zeros((n, 4), np.float32)
        parts["ag"].append(a.get("observation.achieved_goal", zeros).astype(np.float32))
        parts["dg"].append(a.get("observation.desired_goal", zeros).astype(np.float32))
        parts["rew"].append(a["next.reward"].reshape(n).astype(np.float32))
        parts["done"].append(a["next.done"].reshape(n).astype(bool))
        parts["ep"].append(np.full(n, episode.index, np.int64))
        index.append(offset + np.arange(n - 1))
        next_index.append(offset + np.arange(1, n))
        offset += n
    if offset == 0:
        raise BadInputError("has no episodes", folder.root)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Transitions(cat["img"], cat["st"], cat["act"], cat["ag"], cat["dg"], cat["rew"], cat["done"],
                       cat["ep"], np.concatenate(index), np.concatenate(next_index))
