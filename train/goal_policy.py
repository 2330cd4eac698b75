"""The image policy of the MGH stage: a frozen frame encoder, the state normaliser and the DDPG actor.

Why a frozen encoder: a CNN trained end to end by the critic costs most of a
DDPG update on two CPU cores (Stable-Baselines3's CnnPolicy manages about 13
updates/s here). Every logged frame already carries the target detector's label
(``observation.achieved_goal``), so the encoder is fitted once, before RL, to
predict that label from the 64x64 frame; then it is frozen, each frame is
encoded once when it enters the replay buffer, and the actor and critic are
small MLPs on ``[features, normalised IMU state]`` plus the goal. Generated
frames of the world model go through the same encoder, so real and imagined
transitions look alike to the learner.

A :class:`GoalPolicy` flies wherever frames come from: the QuadRoom env
(batched, in evaluation), or any ``Vehicle`` through :class:`PolicyPilot`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mghdata.errors import BadInputError
from mghdata.quadroom.pilots import Pilot
from mghdata.quadroom.target import DESIRED_GOAL
from mghdata.vehicles.base import Observation
from train.checkpoint import load_sidecar, load_state, load_weights, save_weights
from train.nets import mlp
from train.world_model import Normaliser, images_to_tensor

FORMAT_VERSION = 1
ACTION_DIM = 3
"""roll, pitch, throttle (the paper's Table 1); yaw is held at 0."""
GOAL_DIM = 4


class FrameEncoder(nn.Module):
    """64x64 RGB -> ``features`` numbers; a linear head reads the target label off them."""

    def __init__(self, image_size: int = 64, features: int = 64) -> None:
        super().__init__()
        self.image_size, self.n_features = image_size, features
        self.conv = nn.Sequential(
            nn.Conv2d(3, 16, 5, 2, 2), nn.ReLU(), nn.Conv2d(16, 32, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(), nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(), nn.Flatten())
        self.project = nn.Sequential(nn.Linear(32 * (image_size // 16) ** 2, features), nn.ReLU())
        self.label_head = nn.Linear(features, GOAL_DIM)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Images in [-1, 1] (``images_to_tensor``) -> features."""
        return self.project(self.conv(images))

    @torch.no_grad()
    def encode(self, images: np.ndarray, batch: int = 512) -> np.ndarray:
        """uint8 frames (N, H, W, 3) -> float32 features (N, features)."""
        self.eval()
        parts = [self(images_to_tensor(images[i:i + batch])).numpy() for i in range(0, len(images), batch)]
        return np.concatenate(parts) if parts else np.zeros((0, self.n_features), np.float32)


def fit_encoder(images: np.ndarray, labels: np.ndarray, epochs: int = 8, batch_size: int = 128, lr: float = 1e-3,
                seed: int = 0, features: int = 64) -> tuple[FrameEncoder, list[float]]:
    """Fit a :class:`FrameEncoder` to predict the detector's labels; returns it and the loss per epoch."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    encoder = FrameEncoder(images.shape[1], features)
    opt = torch.optim.Adam(encoder.parameters(), lr=lr)
    targets = torch.from_numpy(np.asarray(labels, np.float32))
    history = []
    encoder.train()
    for _ in range(epochs):
        order, total = rng.permutation(len(images)), 0.0
        for start in range(0, len(order), batch_size):
            rows = order[start:start + batch_size]
            loss = F.mse_loss(encoder.label_head(encoder(images_to_tensor(images[rows]))), targets[rows])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(rows)
        history.append(total / len(images))
    return encoder.eval(), history


class GoalPolicy:
    """``(images, states, goals) -> actions in [-1, 1]^3``, batched; saved as one safetensors file."""

    def __init__(self, encoder: FrameEncoder, actor: nn.Module, normaliser: Normaliser, hidden: tuple[int, ...],
                 meta: dict | None = None) -> None:
        self.encoder, self.actor, self.normaliser = encoder.eval(), actor, normaliser
        self.hidden, self.meta = tuple(hidden), dict(meta or {})

    @property
    def obs_dim(self) -> int:
        return self.encoder.n_features + len(self.normaliser.mean)

    def observe(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        """The learner's observation vectors: frame features and the normalised IMU state."""
        return np.concatenate([self.encoder.encode(images), self.normaliser.encode(states)], -1).astype(np.float32)

    @torch.no_grad()
    def act_on(self, obs: np.ndarray, goals: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.concatenate([obs, goals], -1).astype(np.float32))
        return torch.tanh(self.actor(x)).numpy()

    def __call__(self, images: np.ndarray, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return self.act_on(self.observe(images, states), goals)

    def save(self, path: str | Path, extra: dict | None = None) -> None:
        tensors = {f"encoder.{k}": v for k, v in self.encoder.state_dict().items()}
        tensors.update({f"actor.{k}": v for k, v in self.actor.state_dict().items()})
        save_weights(path, tensors, {"format_version": FORMAT_VERSION, "kind": "goal_policy",
                                     "image_size": self.encoder.image_size, "features": self.encoder.n_features,
                                     "hidden": list(self.hidden), "state_mean": self.normaliser.mean.tolist(),
                                     "state_std": self.normaliser.std.tolist(), **self.meta, **(extra or {})})

    @classmethod
    def load(cls, path: str | Path) -> GoalPolicy:
        """A ``.safetensors`` policy, or a run folder's final one; damage is a one-line error."""
        path = Path(path)
        if path.is_dir():
            path = path / "checkpoints" / "policy.safetensors"
        meta = load_sidecar(path, "policy", kinds=("goal_policy",), format_version=FORMAT_VERSION)
        try:
            encoder = FrameEncoder(int(meta["image_size"]), int(meta["features"]))
            normaliser = Normaliser(np.asarray(meta["state_mean"], np.float32),
                                    np.asarray(meta["state_std"], np.float32))
            hidden = tuple(int(h) for h in meta["hidden"])
            actor = mlp(encoder.n_features + len(normaliser.mean) + GOAL_DIM, ACTION_DIM, hidden)
        except (ValueError, KeyError, TypeError) as exc:
            raise BadInputError(f"sidecar is damaged or not an mghdata policy ({exc.__class__.__name__}: {exc})",
                                path.with_suffix(".json")) from None
        weights = load_weights(path, "policy")
        for prefix, module in (("encoder.", encoder), ("actor.", actor)):
            load_state(module, {k.removeprefix(prefix): v for k, v in weights.items() if k.startswith(prefix)},
                       path, "policy")
        return cls(encoder, actor, normaliser, hidden, meta)


class PolicyPilot(Pilot):
    """A trained policy flying a ``Vehicle``: the latest frame, resized as ``convert`` does, and the IMU."""

    name = "policy"

    def __init__(self, policy: GoalPolicy) -> None:
        self.policy = policy
        self.size = policy.encoder.image_size

    def act(self, obs: Observation) -> np.ndarray:
        if not obs.frames:
            return np.zeros(4)  # no frame yet this tick: hold (the safety layer hovers)
        frame = cv2.resize(obs.frames[-1].image, (self.size, self.size), interpolation=cv2.INTER_AREA)
        action = self.policy(frame[None], obs.state[None].astype(np.float32), DESIRED_GOAL[None])[0]
        return np.append(action, 0.0)
