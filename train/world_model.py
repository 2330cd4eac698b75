"""The world model: a conditional generator of next frames and states, and its discriminator.

``G(image_t, state_t, action_t, z) -> (image_t+1, state_t+1)`` is a small U-Net: the
condition (normalised state and action) is broadcast as extra channels of the first
layer (``ConditionedConv``) and again at the 4x4 bottleneck, so every layer sees the
action. Its output is a flow field that warps the current frame plus a residual for what
the warp brings in from outside the frame: the camera moving through a textured room
makes the next frame mostly the current one, moved, and a warp keeps its edges sharp
where synthesising pixels blurs them. The warp is the camera's own motion, a rigid
camera's rotation and translation whose parallax a per-pixel inverse depth read off the
frame scales, as a pinhole camera sees it, plus a free flow of at most half a pixel on
top. The motion itself comes from the condition alone (the airframe's state and commands
decide it); only the depth needs the frame. Training regresses it on the logged pair's
optical flow (``train/motion.py``). The state head predicts the change of state.
``D(s_t, a_t, s_t+1)`` sees both frames, both states and the action, with spectral
normalisation on every layer (the paper's Figure 1). About 1.05 M generator and 0.1 M
discriminator parameters, and no convolution at full resolution, so it trains on a CPU.

A :class:`WorldModel` bundles the generator with its normaliser statistics and
labels what it predicts with the same detector and success rule as the logs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils import spectral_norm

from mghdata.errors import BadInputError
from mghdata.quadroom.target import TargetDetector, goal_reached
from train.checkpoint import load_sidecar, load_state, load_weights, save_weights

FORMAT_VERSION = 6
"""6: a rigid camera (rotation, translation, learned focal lengths), a bounded free flow and the residual only
outside the frame (5: a free homography and translation read off the condition alone; 4: off the bottleneck too;
3: a free parallax flow instead of the inverse depth; 2: one first-layer convolution of frames and condition;
1: no homography head)."""
WHAT = "world-model"
"""What checkpoint errors call it."""


@dataclass(frozen=True)
class Architecture:
    image_size: int = 64
    """Square frames, a multiple of 16."""
    state_dim: int = 6
    action_dim: int = 4
    noise_dim: int = 16
    width: int = 24
    """Channels of the generator's first encoder level; later levels double it, up to 4x."""
    previous_action: bool = False
    """Also condition on the action before a_t: with the airframe's command latency, part of the
    motion from t to t+1 is the previous command's (``train gan`` turns it on unless given
    ``--no-previous-action``; off here, a bare generator has the paper's inputs)."""
    disc_width: int = 16
    """The same for the discriminator: it runs on three batches a step, so it is kept lean."""
    free_flow_limit: float = 0.5
    """Largest free flow on top of the camera's motion, pixels (tanh-bounded): the camera and the depth must
    explain the motion, the free flow only touches it up."""


def _identity_grid(image: torch.Tensor) -> torch.Tensor:
    """The sampling grid of "no motion" for ``grid_sample`` (B, H, W, 2) in [-1, 1]."""
    theta = torch.eye(2, 3, device=image.device).expand(image.shape[0], 2, 3)
    return F.affine_grid(theta, list(image.shape), align_corners=False)


def _camera_motion(params: torch.Tensor, inverse_depth: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Points of ``grid`` (B, H, W, 2) moved by a camera: ``params`` (B, 11) are the homography
    I + params[:, :8] and a translation t = params[:, 8:], scaled per point by ``inverse_depth`` (B, H, W).

    A pinhole camera that rotates by R and moves by T maps the point at pixel p and inverse depth
    rho to ``dehomogenise(K R K^-1 p + rho K T)``: the homography is the rotation's (and a far
    plane's) part, rho t the translation's parallax, exact for finite motions.
    """
    h = torch.cat([params[:, :8], torch.zeros_like(params[:, :1])], 1).view(-1, 3, 3)
    h = h + torch.eye(3, device=params.device)
    points = torch.cat([grid, torch.ones_like(grid[..., :1])], -1).flatten(1, 2)  # (B, HW, 3)
    mapped = points @ h.transpose(1, 2) + inverse_depth.flatten(1)[..., None] * params[:, None, 8:]
    depth = mapped[..., 2:].clamp(min=0.1)  # a homography folding the frame over is not a camera motion
    return (mapped[..., :2] / depth).view_as(grid)


def rigid_camera_motion(motion: torch.Tensor, focal: torch.Tensor) -> torch.Tensor:
    """``_camera_motion``'s homography and translation of a pinhole camera with focal lengths ``focal`` (2,)
    in grid units that turns by the rotation vector ``motion[:, :3]`` (radians) and moves by ``motion[:, 3:]``
    (camera axes, in units of the inverse depth): ``H = K R K^-1``, ``t = K T``, scaled so that H[2, 2] = 1."""
    w = motion[:, :3]
    zero = torch.zeros_like(w[:, 0])
    skew = torch.stack([zero, -w[:, 2], w[:, 1], w[:, 2], zero, -w[:, 0], -w[:, 1], w[:, 0], zero], 1).view(-1, 3, 3)
    K = torch.diag(torch.cat([focal, focal.new_ones(1)]))
    H = K @ torch.linalg.matrix_exp(skew) @ torch.linalg.inv(K)
    scale = H[:, 2, 2:3]
    eye = torch.eye(3, dtype=motion.dtype, device=motion.device)
    return torch.cat([(H / scale[..., None] - eye).flatten(1)[:, :8], (motion[:, 3:] @ K.T) / scale], 1)


def _cond_map(cond: torch.Tensor, size: int) -> torch.Tensor:
    return cond[:, :, None, None].expand(-1, -1, size, size)


class ConditionedConv(nn.Module):
    """A strided 4x4 convolution of the frames and of the condition broadcast as constant channels.

    The same function as convolving ``cat(image, condition map)``, zero border included (there the
    condition's weights fall partly off the frame, which tells the layer where the border is), but
    computed as the frames' convolution plus, per condition channel, the pattern its weights leave
    on an all-ones map: the frames need no gradient, and on two CPU cores the backward pass of a
    full-resolution input costs as much as the rest of a layer.
    """

    def __init__(self, in_channels: int, out_channels: int, cond_dim: int, spectral: bool = False) -> None:
        super().__init__()
        wrap = spectral_norm if spectral else (lambda module: module)
        self.conv = wrap(nn.Conv2d(in_channels, out_channels, 4, 2, 1))
        self.cond = wrap(nn.Conv2d(cond_dim, out_channels, 4, 2, 1, bias=False))

    def forward(self, image: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        weight = self.cond.weight  # (out, cond, 4, 4)
        ones = image.new_ones(1, 1, *image.shape[-2:])
        # each condition channel's response to a constant 1: (cond, out, H/2, W/2)
        patterns = F.conv2d(ones, weight.transpose(0, 1).reshape(-1, 1, 4, 4), stride=2, padding=1)
        patterns = patterns.view(weight.shape[1], weight.shape[0], *patterns.shape[-2:])
        return self.conv(image) + torch.einsum("bc,cohw->bohw", cond.to(patterns.dtype), patterns)


class Generator(nn.Module):
    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        w, c = arch.width, arch.state_dim + arch.action_dim * (2 if arch.previous_action else 1)
        self.cond = nn.Sequential(nn.Linear(c, 32), nn.ReLU(), nn.Linear(32, 8))

        def down(i: int, o: int) -> nn.Module:
            return nn.Sequential(nn.Conv2d(i, o, 4, 2, 1), nn.BatchNorm2d(o), nn.LeakyReLU(0.2))

        def up(i: int, o: int) -> nn.Module:
            return nn.Sequential(nn.ConvTranspose2d(i, o, 4, 2, 1), nn.BatchNorm2d(o), nn.ReLU())

        self.d1 = ConditionedConv(3, w, 8)
        self.d1_act = nn.Sequential(nn.BatchNorm2d(w), nn.LeakyReLU(0.2))
        self.d2, self.d3, self.d4 = down(w, 2 * w), down(2 * w, 4 * w), down(4 * w, 4 * w)
        self.bottleneck = nn.Sequential(nn.Conv2d(4 * w + 8 + arch.noise_dim, 4 * w, 3, 1, 1), nn.ReLU())
        self.u1, self.u2, self.u3 = up(8 * w, 4 * w), up(8 * w, 2 * w), up(4 * w, w)
        # pix2pix's outermost layer: the image comes straight from the 32x32 features, so no
        # convolution runs at full resolution (it would cost more than the rest of the network).
        self.to_image = nn.ConvTranspose2d(2 * w, 3, 4, 2, 1)
        nn.init.zeros_(self.to_image.weight)  # start as "the frame does not change"
        nn.init.zeros_(self.to_image.bias)
        # Motion, at half resolution: a free flow field on top of the camera's motion (below) and an
        # inverse depth per pixel, which warp the current frame; the residual above paints what the
        # warp cannot (new content at the edges). The flow and the residual start at zero. One
        # convolution gives both maps: with one or two output channels it costs as much as with three.
        self.to_flow_and_depth = nn.Conv2d(2 * w, 3, 3, 1, 1)
        nn.init.zeros_(self.to_flow_and_depth.weight.data[:2])
        nn.init.zeros_(self.to_flow_and_depth.bias.data[:2])
        cells = (arch.image_size // 16) ** 2  # the bottleneck is image_size / 16 on a side
        self.state_head = nn.Sequential(nn.Linear(4 * w * cells + c, 128), nn.ReLU(), nn.Linear(128, arch.state_dim))
        # The camera's own motion: a rigid camera's rotation (3) and translation (3), whose parallax the
        # inverse depth scales (``rigid_camera_motion``, ``_camera_motion``). It is read off the condition
        # alone: the airframe's motion over a step follows from its velocity, acceleration (hence tilt)
        # and commands (bench/bench_camera_motion.py), and only the depth needs the frame; given the frame's
        # features as well the head fits the training pairs' motions instead. Six numbers, not a free
        # homography's eight and a translation. It starts as "nothing moves".
        self.camera_head = nn.Sequential(nn.Linear(c, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(),
                                         nn.Linear(128, 6))
        nn.init.zeros_(self.camera_head[-1].weight)
        nn.init.zeros_(self.camera_head[-1].bias)
        # Focal lengths in grid units (x, y), learned: 1.5 is about the Tello's field of view.
        self.log_focal = nn.Parameter(torch.full((2,), float(np.log(1.5))))

    def forward(self, image: torch.Tensor, state: torch.Tensor, action: torch.Tensor,
                z: torch.Tensor | None = None, previous_action: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Images in [-1, 1] (B, 3, H, W), normalised states; returns next image and next state.

        ``previous_action`` is required by, and only used by, a generator with ``arch.previous_action``.
        """
        next_image, next_state, _ = self.predict_with_flow(image, state, action, z, previous_action)
        return next_image, next_state

    def predict_with_flow(self, image: torch.Tensor, state: torch.Tensor, action: torch.Tensor,
                          z: torch.Tensor | None = None, previous_action: torch.Tensor | None = None
                          ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``forward`` and the backward flow it warped the frame by, (B, 2, H, W) in pixels (x, y)."""
        if self.arch.previous_action:
            if previous_action is None:
                raise ValueError("this world model is conditioned on the previous action; pass previous_action")
            action = torch.cat([action, previous_action], dim=1)
        cond = torch.cat([state, action], dim=1)
        c = self.cond(cond)
        if z is None:
            z = torch.randn(image.shape[0], self.arch.noise_dim, device=image.device)
        e1 = self.d1_act(self.d1(image, c))
        e2 = self.d2(e1)
        e3 = self.d3(e2)
        e4 = self.d4(e3)
        b = self.bottleneck(torch.cat([e4, _cond_map(torch.cat([c, z], 1), e4.shape[-1])], 1))
        x = self.u1(torch.cat([b, e4], 1))
        x = self.u2(torch.cat([x, e3], 1))
        x = self.u3(torch.cat([x, e2], 1))
        # The next frame is this frame, moved: warp it by the predicted flow, then correct it.
        features = torch.cat([x, e1], 1)
        summary = torch.cat([b.flatten(1), cond], 1)
        maps, residual = self.to_flow_and_depth(features), self.to_image(features)
        # The warp is geometry and the heads are small: both run in float32 whatever precision the
        # convolutions ran in, as sub-pixel motions need it (bfloat16 keeps 8 bits).
        with torch.autocast(image.device.type, enabled=False):
            summary = summary.float()
            identity = _identity_grid(image)
            maps = F.interpolate(maps.float(), size=image.shape[-2:], mode="bilinear", align_corners=False)
            free_flow, inverse_depth = maps[:, :2].permute(0, 2, 3, 1), F.softplus(maps[:, 2])
            limit = 2 * self.arch.free_flow_limit / image.shape[-1]  # pixels -> grid units
            free_flow = limit * torch.tanh(free_flow / limit)
            motion = rigid_camera_motion(self.camera_head(cond.float()), self.log_focal.exp())
            grid = _camera_motion(motion, inverse_depth, identity) + free_flow
            flow = (grid - identity).permute(0, 3, 1, 2)
            warped = F.grid_sample(image, grid, mode="bilinear", padding_mode="border", align_corners=False)
            # The residual paints only what the warp brings in from outside the frame: inside, its
            # corrections (pixel-loss blur) move SIFT's keypoints.
            residual = residual.float() * (grid.detach().abs() > 1).any(-1)[:, None]
            next_image = torch.clamp(warped + residual, -1.0, 1.0)
            next_state = state + self.state_head(summary)
        pixels = torch.tensor([image.shape[-1] / 2, image.shape[-2] / 2], device=flow.device)
        return next_image, next_state, flow * pixels[None, :, None, None]


class Discriminator(nn.Module):
    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        w, c = arch.disc_width, 2 * arch.state_dim + arch.action_dim

        def down(i: int, o: int) -> nn.Module:
            return nn.Sequential(spectral_norm(nn.Conv2d(i, o, 4, 2, 1)), nn.LeakyReLU(0.2))

        self.first = ConditionedConv(6, w, c, spectral=True)
        self.body = nn.Sequential(nn.LeakyReLU(0.2), down(w, 2 * w), down(2 * w, 4 * w), down(4 * w, 4 * w))
        self.head = spectral_norm(nn.Linear(4 * w * (arch.image_size // 16) ** 2, 1))

    def forward(self, image: torch.Tensor, next_image: torch.Tensor, state: torch.Tensor, action: torch.Tensor,
                next_state: torch.Tensor) -> torch.Tensor:
        x = self.first(torch.cat([image, next_image], 1), torch.cat([state, action, next_state], 1))
        return self.head(self.body(x).flatten(1)).squeeze(1)


@dataclass
class Normaliser:
    """State statistics of the training data; stored with every checkpoint."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, states: np.ndarray) -> Normaliser:
        return cls(states.mean(0).astype(np.float32), (states.std(0) + 1e-3).astype(np.float32))

    def encode(self, states: np.ndarray) -> np.ndarray:
        return (states - self.mean) / self.std

    def decode(self, states: np.ndarray) -> np.ndarray:
        return states * self.std + self.mean


def images_to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [-1, 1], always in one memory layout: the
    convolutions pick their kernels by it, so frames laid out otherwise (a model's own output)
    would give predictions that differ in the last bits."""
    return torch.from_numpy(images).permute(0, 3, 1, 2).contiguous().float().div(127.5).sub(1.0)


def tensor_to_images(tensor: torch.Tensor) -> np.ndarray:
    return ((tensor.clamp(-1, 1) + 1) * 127.5).round().byte().permute(0, 2, 3, 1).cpu().numpy()


class WorldModel:
    """A trained generator with its normaliser: predicts, labels and rolls out transitions."""

    def __init__(self, generator: Generator, normaliser: Normaliser, kind: str = "gan",
                 device: str | torch.device = "cpu") -> None:
        self.generator = generator.to(device).eval()
        self.normaliser = normaliser
        self.kind = kind
        self.device = torch.device(device)
        self.detector = TargetDetector()

    @property
    def arch(self) -> Architecture:
        return self.generator.arch

    @torch.no_grad()
    def predict(self, images: np.ndarray, states: np.ndarray, actions: np.ndarray, seed: int | None = None,
                previous_actions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Next frames (uint8) and next states (physical units) for a batch.

        ``previous_actions`` (the action before each, zeros at an episode's start) is needed when
        the model was trained with ``--previous-action`` and ignored otherwise.
        """
        generator = torch.Generator().manual_seed(seed) if seed is not None else None
        z = torch.randn(len(images), self.arch.noise_dim, generator=generator).to(self.device)
        s = torch.from_numpy(self.normaliser.encode(states).astype(np.float32)).to(self.device)
        a = torch.from_numpy(np.asarray(actions, np.float32)).to(self.device)
        before = None if previous_actions is None or not self.arch.previous_action else \
            torch.from_numpy(np.asarray(previous_actions, np.float32)).to(self.device)
        next_image, next_state = self.generator(images_to_tensor(images).to(self.device), s, a, z, before)
        return tensor_to_images(next_image), self.normaliser.decode(next_state.cpu().numpy()).astype(np.float32)

    def label(self, images: np.ndarray, desired_goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Achieved goals and sparse rewards of generated frames: the detector and rule of the logs.

        Collisions are not visible in a frame, so a generated transition terminates on success only.
        """
        goals = np.stack([self.detector.detect(image).as_goal() for image in images])
        return goals, goal_reached(goals, desired_goals).astype(np.float32)

    def imagine(self, images: np.ndarray, states: np.ndarray, desired_goals: np.ndarray, policy,
                horizon: int, seed: int = 0, previous_actions: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Roll the model out ``horizon`` steps from real start states under ``policy``.

        ``policy(images, states, goals) -> actions`` is called on batches. Returns flat
        arrays of every imagined transition, with ``step`` and ``rollout`` indices;
        rollouts stop contributing once they reach success. ``previous_actions`` are the
        logged actions before the start states (``Transitions.previous_actions``); along a
        rollout the previous action is the policy's own.
        """
        out: dict[str, list[np.ndarray]] = {k: [] for k in (
            "image", "state", "action", "next_image", "next_state", "achieved_goal", "next_achieved_goal",
            "desired_goal", "reward", "done", "step", "rollout")}
        alive = np.ones(len(images), bool)
        goals, _ = self.label(images, desired_goals)
        for step in range(horizon):
            actions = np.asarray(policy(images, states, desired_goals), np.float32)
            next_images, next_states = self.predict(images, states, actions, seed=seed + step,
                                                    previous_actions=previous_actions)
            next_goals, rewards = self.label(next_images, desired_goals)
            rows = np.flatnonzero(alive)
            for key, value in (("image", images), ("state", states), ("action", actions),
                               ("next_image", next_images), ("next_state", next_states), ("achieved_goal", goals),
                               ("next_achieved_goal", next_goals), ("desired_goal", desired_goals),
                               ("reward", rewards), ("done", rewards > 0)):
                out[key].append(value[rows])
            out["step"].append(np.full(len(rows), step))
            out["rollout"].append(rows)
            alive &= rewards == 0
            images, states, goals, previous_actions = next_images, next_states, next_goals, actions
            if not alive.any():
                break
        return {k: np.concatenate(v) for k, v in out.items()}

    # -- checkpoints: weights as safetensors, everything else in a JSON sidecar --------------------

    def save(self, path: str | Path, extra: dict | None = None) -> None:
        save_weights(path, self.generator.state_dict(),
                     {"format_version": FORMAT_VERSION, "kind": self.kind, "architecture": asdict(self.arch),
                      "state_mean": self.normaliser.mean.tolist(), "state_std": self.normaliser.std.tolist(),
                      **(extra or {})})

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> WorldModel:
        """Load ``path`` (a ``.safetensors`` file or a run folder); damage is a one-line error."""
        path = Path(path)
        if path.is_dir():
            path = path / "checkpoints" / "generator.safetensors"
        sidecar = load_sidecar(path, WHAT, kinds=("gan", "mse"), format_version=FORMAT_VERSION)
        try:
            arch = Architecture(**sidecar["architecture"])
            normaliser = Normaliser(np.asarray(sidecar["state_mean"], np.float32),
                                    np.asarray(sidecar["state_std"], np.float32))
        except (ValueError, KeyError, TypeError) as exc:
            raise BadInputError(f"sidecar is damaged or not an mghdata {WHAT} ({exc.__class__.__name__}: {exc})",
                                path.with_suffix(".json")) from None
        generator = Generator(arch)
        load_state(generator, load_weights(path, WHAT), path, WHAT)
        return cls(generator, normaliser, sidecar.get("kind", "gan"), device)
