"""World model and homography similarity (the paper's RQ3)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from eval.homography import HomographyConfig, HomographyScorer, score_pair, summarise
from mghdata.errors import BadInputError
from mghdata.lerobot.transitions import load_transitions
from mghdata.quadroom.room import CameraSpec, RoomRenderer, rotation_from_rpy
from train.gan import GanConfig, gan_update, low_pass, train
from train.motion import OpticalFlow, warp
from train.world_model import Architecture, Discriminator, Generator, WorldModel

RENDERER = RoomRenderer()
CAMERA = CameraSpec(64, 64)


def _frames(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Current frames, the next frame after a small motion, and unrelated frames."""
    rng = np.random.default_rng(seed)
    cur, nxt, other = [], [], []
    for _ in range(n):
        p, yaw = np.array([rng.uniform(0.5, 3.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.9)]), rng.uniform(-0.4, 0.4)
        cur.append(RENDERER.render(CAMERA, p, rotation_from_rpy(0, 0, yaw)))
        nxt.append(RENDERER.render(CAMERA, p + [0.1, 0.02, 0.0], rotation_from_rpy(0, 0, yaw + 0.02)))
        q = np.array([rng.uniform(0.5, 3.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.9)])
        other.append(RENDERER.render(CAMERA, q, rotation_from_rpy(0, 0, rng.uniform(-0.4, 0.4))))
    return np.stack(cur), np.stack(nxt), np.stack(other)


CUR, NXT, OTHER = _frames(40, seed=0)


def test_identical_prediction_scores_zero_and_a_shift_scores_more() -> None:
    scorer = HomographyScorer()
    assert summarise(scorer.score(CUR, NXT, NXT))["error_mean"] == 0.0
    errors = [summarise(scorer.score(CUR, NXT, np.roll(NXT, d, axis=2)))["error_mean"] for d in (1, 2, 4)]
    assert 0 < errors[0] < errors[1] < errors[2] <= 1.0


def test_separates_near_pairs_from_unrelated_pairs() -> None:
    # RANSAC fits a handful of chance matches exactly; the inlier gate keeps those from scoring as "similar"
    scorer = HomographyScorer()
    near = [s.error for s in scorer.score(CUR, NXT, np.roll(NXT, 1, axis=1))]
    unrelated = [s.error for s in scorer.score(CUR, NXT, OTHER)]
    assert np.mean(np.array(near) < 0.5) >= 0.9
    assert np.mean(np.array(unrelated) > 0.5) >= 0.9


def test_unscorable_pairs_are_counted_not_dropped() -> None:
    blank = np.full_like(CUR[:5], 128)
    summary = summarise(HomographyScorer().score(blank, blank, blank))
    assert summary["pairs"] == 5 and summary["real_unscorable"] == 5 and summary["error_mean"] is None


def test_matches_an_independent_opencv_computation() -> None:
    cfg = HomographyConfig(tau=3.0, min_inliers=10, upscale=1, ratio=0.75, ransac_threshold=3.0)
    current, real, generated = CUR[3], NXT[3], np.roll(NXT[3], 2, axis=1)
    score = score_pair(current, real, generated, cfg)
    sift, matcher = cv2.SIFT_create(), cv2.BFMatcher(cv2.NORM_L2)

    def fit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ka, da = sift.detectAndCompute(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), None)
        kb, db = sift.detectAndCompute(cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), None)
        good = [m for m, n in matcher.knnMatch(da, db, k=2) if m.distance < 0.75 * n.distance]
        src = np.float32([ka[m.queryIdx].pt for m in good])
        dst = np.float32([kb[m.trainIdx].pt for m in good])
        H, mask = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
        return H, src[mask.ravel() == 1]

    H_real, support = fit(current, real)
    H_gen, _ = fit(current, generated)
    a = cv2.perspectiveTransform(support.reshape(-1, 1, 2).astype(np.float64), H_gen).reshape(-1, 2)
    b = cv2.perspectiveTransform(support.reshape(-1, 1, 2).astype(np.float64), H_real).reshape(-1, 2)
    expected = np.mean(np.minimum(np.linalg.norm(a - b, axis=1) / 3.0, 1.0))
    assert score.status == "scored"
    assert score.error == pytest.approx(expected, abs=0.05)  # RANSAC is randomised: close, not equal


def test_optical_flow_targets_show_the_logged_motion() -> None:
    flow = OpticalFlow()(CUR, NXT)
    assert flow.shape == (len(CUR), 2, 64, 64) and flow.dtype == np.float32
    error = [np.abs(f.astype(float) - n).mean() for f, n in zip(CUR, NXT)]
    warped = [np.abs(warp(c, f).astype(float) - n).mean() for c, f, n in zip(CUR, flow, NXT)]
    assert np.median(warped) < 0.5 * np.median(error)  # warping by the flow explains most of the change
    shifted = OpticalFlow()(CUR[:4], np.roll(CUR[:4], 2, axis=2))  # next(x) = current(x - 2)
    assert np.allclose(np.median(shifted[:, :, 8:-8, 8:-8], axis=(2, 3)), [-2, 0], atol=0.25)


def test_trusted_flow_targets_match_the_true_flow() -> None:
    rng = np.random.default_rng(1)
    current, after, true = [], [], []
    for _ in range(12):
        p = np.array([rng.uniform(0.5, 3.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.9)])
        tilt = rng.uniform(-0.1, 0.1, 3)
        now = (p, rotation_from_rpy(*tilt))
        later = (p + rng.uniform(-0.1, 0.1, 3), rotation_from_rpy(*(tilt + rng.uniform(-0.05, 0.05, 3))))
        current.append(RENDERER.render(CAMERA, *now))
        after.append(RENDERER.render(CAMERA, *later))
        true.append(RENDERER.backward_flow(CAMERA, now, later))
    flow, trusted = OpticalFlow().with_confidence(np.stack(current), np.stack(after))
    assert trusted.shape == (12, 64, 64) and trusted.dtype == bool
    error = np.hypot(*(flow - np.stack(true)).transpose(1, 0, 2, 3))[:, 6:-6, 6:-6]
    inner = trusted[:, 6:-6, 6:-6]
    assert inner.mean() > 0.9
    assert error[inner].mean() < 0.15  # pixels, against motions of about 2 px
    assert error[~inner].mean() > 2 * error[inner].mean()  # the check rejects the wrong pixels


def _untrained_generator():
    """A fresh 32x32 generator in eval mode with two random frames and zero states and actions."""
    import torch

    G = Generator(Architecture(image_size=32, width=8)).eval()
    return G, torch.rand(2, 3, 32, 32) * 2 - 1, torch.zeros(2, 6), torch.zeros(2, 4)


def test_generator_starts_as_no_motion_and_its_camera_moves_the_frame() -> None:
    import torch

    G, image, state, action = _untrained_generator()
    with torch.no_grad():
        next_image, _, flow = G.predict_with_flow(image, state, action)
        assert torch.allclose(next_image, image, atol=1e-5) and flow.abs().max() < 1e-6
        # A sideways move at a constant inverse depth shifts every pixel alike: rho * f * T grid units.
        G.to_flow_and_depth.weight[2] = 0.0
        G.to_flow_and_depth.bias[2] = 1.0
        rho, f = float(torch.nn.functional.softplus(torch.tensor(1.0))), float(G.log_focal.exp()[0])
        G.camera_head[-1].bias[3] = 2 / 16 / (rho * f)  # 2 pixels of a 32-pixel frame
        _, _, flow = G.predict_with_flow(image, state, action)
    assert torch.allclose(flow[:, 0], torch.full_like(flow[:, 0], 2.0), atol=1e-4)
    assert flow[:, 1].abs().max() < 1e-4
    # In bfloat16 the layers lose precision, but the warp stays float32: a slight turn and a move of
    # 1.3 pixels come out as in float32 (bfloat16 keeps 8 bits).
    with torch.no_grad():
        G.camera_head[-1].bias[1], G.camera_head[-1].bias[3] = 0.01, 1.3 / 16 / (rho * f)
        _, _, flow = G.predict_with_flow(image, state, action)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            warped, _, flow_bf16 = G.predict_with_flow(image, state, action)
    assert warped.dtype == torch.float32 and flow_bf16.dtype == torch.float32
    assert torch.allclose(flow_bf16, flow, atol=1e-4)


def test_the_rigid_camera_is_a_pinhole_cameras_rotation_and_translation() -> None:
    import torch

    from train.world_model import rigid_camera_motion

    f = np.array([1.3, 1.7])
    K, K_inv = np.diag([*f, 1.0]), np.diag([*(1 / f), 1.0])
    w, T = np.array([0.05, -0.08, 0.1]), np.array([0.2, -0.1, 0.3])
    angle, axis = np.linalg.norm(w), w / np.linalg.norm(w)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew  # Rodrigues
    H, t = K @ R @ K_inv, K @ T
    expected = np.concatenate([(H / H[2, 2] - np.eye(3)).ravel()[:8], t / H[2, 2]])
    got = rigid_camera_motion(torch.tensor(np.concatenate([w, T])[None]), torch.tensor(f))
    assert np.allclose(got.numpy()[0], expected, atol=1e-9)


def test_the_free_flow_is_bounded_and_the_residual_paints_only_outside_the_frame() -> None:
    """The camera and the depth carry the motion; the residual only fills what the warp brings in."""
    import torch

    G, image, state, action = _untrained_generator()
    image = image * 0.4  # away from the clamp at +-1, so that a residual always shows
    z = torch.zeros(len(image), G.arch.noise_dim)
    with torch.no_grad():
        G.to_flow_and_depth.bias[:2] = 5.0  # a huge free flow asked for...
        _, _, flow = G.predict_with_flow(image, state, action, z)
        assert flow.abs().max() <= G.arch.free_flow_limit + 1e-6  # ...comes out within its bound
        G.to_flow_and_depth.bias[:2] = 0.0
        G.to_image.bias[:] = 0.5  # a residual everywhere...
        next_image, _, _ = G.predict_with_flow(image, state, action, z)
        assert torch.equal(next_image, image)  # ...is not painted while nothing leaves the frame
        G.camera_head[-1].bias[4] = 0.2  # move so that rows at one edge come from beyond the frame
        warped, _, flow = G.predict_with_flow(image, state, action, z)
    pixel = torch.arange(32, dtype=torch.float32) + 0.5
    source = torch.stack([pixel[None, :] + flow[:, 0], pixel[:, None] + flow[:, 1]])  # where each pixel samples
    outside = ((source < 0) | (source > 32)).any(0)
    assert outside.any() and not outside.all()
    with torch.no_grad():
        G.to_image.bias[:] = 0.0
        plain, _, _ = G.predict_with_flow(image, state, action, z)
    changed = (warped - plain).abs().amax(1) > 1e-6
    assert torch.equal(changed, outside)


def test_camera_motion_is_a_pinhole_cameras_reprojection() -> None:
    """Homography + inverse depth x translation moves each pixel where a pinhole camera that rotates
    and translates sees the 3-D point behind it, for a finite motion and a scene of varying depth."""
    import torch

    from train.world_model import _camera_motion

    rng = np.random.default_rng(0)
    f = 1.2  # focal length in grid units
    K, K_inv = np.diag([f, f, 1.0]), np.diag([1 / f, 1 / f, 1.0])
    R = rotation_from_rpy(0.05, -0.08, 0.1)
    T = np.array([0.2, -0.1, 0.3])
    grid = rng.uniform(-1, 1, (1, 6, 7, 2))
    depth = rng.uniform(1.0, 4.0, (1, 6, 7))
    rays = np.concatenate([grid, np.ones((1, 6, 7, 1))], -1) @ K_inv  # (x / f, y / f, 1)
    moved = (rays * depth[..., None]) @ R.T + T
    expected = (moved @ K.T)[..., :2] / moved[..., 2:]
    H, t = K @ R @ K_inv, K @ T
    params = np.concatenate([(H / H[2, 2] - np.eye(3)).ravel()[:8], t / H[2, 2]])[None]
    got = _camera_motion(torch.tensor(params), torch.tensor(1 / depth), torch.tensor(grid))
    assert np.allclose(got.numpy(), expected, atol=1e-9)
    # At infinite depth the translation shows no parallax: the homography alone.
    far = _camera_motion(torch.tensor(params), torch.zeros(1, 6, 7, dtype=torch.float64), torch.tensor(grid)).numpy()
    rotated = (np.concatenate([grid, np.ones((1, 6, 7, 1))], -1)) @ (H / H[2, 2]).T
    assert np.allclose(far, rotated[..., :2] / rotated[..., 2:], atol=1e-9)


def test_generator_moves_near_pixels_more_than_far_ones_when_it_translates() -> None:
    """The translation's parallax scales with the inverse depth the generator reads off the frame."""
    import torch

    G, image, state, action = _untrained_generator()
    with torch.no_grad():
        _, _, flow = G.predict_with_flow(image, state, action)
        assert flow.abs().max() < 1e-6  # no translation yet: nothing moves whatever the depth
        G.camera_head[-1].bias[3] = 0.1  # a sideways translation
        G.to_flow_and_depth.weight[2] = 0.0
        G.to_flow_and_depth.bias[2] = 1.0
        _, _, flow = G.predict_with_flow(image, state, action)
        inverse_depth, f = torch.nn.functional.softplus(torch.tensor(1.0)), G.log_focal.exp()[0]
        assert torch.allclose(flow[:, 0], torch.full_like(flow[:, 0], float(inverse_depth * f * 0.1 * 16)), atol=1e-4)
        G.to_flow_and_depth.bias[2] = 3.0  # nearer everywhere: more motion
        _, _, nearer = G.predict_with_flow(image, state, action)
    assert (nearer[:, 0] > flow[:, 0] + 1.0).all()


def test_only_the_depth_of_the_camera_motion_comes_from_the_frame() -> None:
    """The camera's rotation is read off the state and action alone: any frame under the same condition
    moves the same way until the translation (whose parallax needs the depth) comes in."""
    import torch

    G, image, state, action = _untrained_generator()
    other = torch.flip(image, dims=[0])  # the same conditions, other frames
    assert not torch.equal(image, other)
    with torch.no_grad():
        G.camera_head[-1].weight.normal_(0, 0.05)
        G.camera_head[-1].weight[3:] = 0.0  # rotation only: no translation
        G.camera_head[-1].bias[3:] = 0.0
        _, _, flow = G.predict_with_flow(image, state, action)
        _, _, other_flow = G.predict_with_flow(other, state, action)
        assert flow.abs().mean() > 0.1 and torch.allclose(flow, other_flow, atol=1e-5)
        G.camera_head[-1].bias[3] = 0.1  # a sideways translation: now the depth of each frame counts
        _, _, flow = G.predict_with_flow(image, state, action)
        _, _, other_flow = G.predict_with_flow(other, state, action)
    assert (flow - other_flow).abs().mean() > 1e-3


def test_a_prediction_does_not_depend_on_how_its_frames_are_laid_out_in_memory() -> None:
    """A model's own output (an NHWC view of NCHW memory) predicts exactly as a copy of it: imagined
    rollouts feed predictions back, and they must equal ``predict`` on the same frames."""
    import torch

    from train.world_model import Normaliser

    torch.manual_seed(0)
    G = Generator(Architecture(width=8))
    with torch.no_grad():  # move the frame, so that rounding to pixels can show any difference
        G.camera_head[-1].weight.normal_(0, 0.05)
    model = WorldModel(G, Normaliser(np.zeros(6, np.float32), np.ones(6, np.float32)))
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)
    states, actions = rng.normal(size=(4, 6)).astype(np.float32), np.tile([0.0, 0.5, 0.0, 0.0], (4, 1))
    predicted, _ = model.predict(frames, states, actions, seed=0)
    assert not predicted.flags.c_contiguous
    again, _ = model.predict(predicted, states, actions, seed=1)
    assert np.array_equal(again, model.predict(predicted.copy(), states, actions, seed=1)[0])


def test_conditioned_conv_is_a_convolution_of_frames_and_condition_channels() -> None:
    """The split first layer computes exactly the convolution of the frames stacked with the condition
    broadcast as constant channels, zero-padded border included."""
    import torch
    import torch.nn.functional as F

    from train.world_model import ConditionedConv

    torch.manual_seed(0)
    layer = ConditionedConv(3, 5, 4)
    image, cond = torch.randn(2, 3, 16, 16), torch.randn(2, 4)
    stacked = torch.cat([image, cond[:, :, None, None].expand(-1, -1, 16, 16)], 1)
    weight = torch.cat([layer.conv.weight, layer.cond.weight], 1)
    expected = F.conv2d(stacked, weight, layer.conv.bias, stride=2, padding=1)
    assert torch.allclose(layer(image, cond), expected, atol=1e-5)


def test_the_discriminators_low_pass_hides_a_warps_resampling_softness() -> None:
    """A warp that moves the frame by half a pixel averages neighbours and loses the finest texture, one
    that moves it by a whole pixel does not; after ``disc_blur``'s low-pass both look alike, so the
    discriminator can no longer prefer whole-pixel motions for their sharpness."""
    import torch
    import torch.nn.functional as F

    frames = torch.from_numpy(NXT[:8]).permute(0, 3, 1, 2).float() / 127.5 - 1

    def shifted(pixels: float) -> torch.Tensor:
        theta = torch.tensor([[1.0, 0.0, 2 * pixels / 64], [0.0, 1.0, 0.0]]).expand(len(frames), 2, 3)
        grid = F.affine_grid(theta, list(frames.shape), align_corners=False)
        return F.grid_sample(frames, grid, align_corners=False, padding_mode="border")[..., 4:-4, 4:-4]

    def fine_texture(x: torch.Tensor) -> float:
        return (x[..., :, 1:] - x[..., :, :-1]).pow(2).mean().item()

    sigma = GanConfig(dataset="-", output="-").disc_blur
    half, whole = shifted(0.5), shifted(1.0)
    assert fine_texture(half) < 0.6 * fine_texture(whole)
    assert fine_texture(low_pass(half, sigma)) > 0.9 * fine_texture(low_pass(whole, sigma))
    assert low_pass(frames, sigma).mean().item() == pytest.approx(frames.mean().item(), abs=1e-4)
    assert low_pass(frames, 0.0) is frames


def test_bf16_and_fp32_updates_agree() -> None:
    """One GAN step in each precision from the same weights: the same losses to bfloat16's precision,
    and the discriminator takes gradients again after the generator's step."""
    import torch

    arch = Architecture(image_size=32, width=8, disc_width=8)
    gen = torch.Generator().manual_seed(0)
    b = {"image": torch.rand(8, 3, 32, 32, generator=gen) * 2 - 1,
         "next_image": torch.rand(8, 3, 32, 32, generator=gen) * 2 - 1,
         "state": torch.randn(8, 6, generator=gen), "next_state": torch.randn(8, 6, generator=gen),
         "action": torch.rand(8, 4, generator=gen), "previous_action": torch.rand(8, 4, generator=gen),
         "flow": torch.randn(8, 2, 32, 32, generator=gen), "flow_trusted": torch.rand(8, 32, 32, generator=gen) < 0.9}
    losses = {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        G, D = Generator(arch), Discriminator(arch)
        opt_g, opt_d = torch.optim.Adam(G.parameters(), 2e-4), torch.optim.Adam(D.parameters(), 2e-4)
        torch.manual_seed(1)
        losses[precision] = gan_update(GanConfig(dataset="-", output="-", precision=precision), G, D, opt_g, opt_d, b)
        assert all(p.requires_grad for p in D.parameters())
    for key in ("d", "recon", "state", "flow"):
        assert losses["bf16"][key] == pytest.approx(losses["fp32"][key], rel=0.05), key


def test_training_lowers_reconstruction_and_keeps_the_discriminator_informative(gan_run: Path) -> None:
    rows = [json.loads(line) for line in (gan_run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 12
    assert rows[-1]["train_recon"] < 0.8 * rows[0]["train_recon"]
    assert rows[-1]["val_recon"] < rows[0]["val_recon"]
    assert rows[-1]["train_flow"] < 0.8 * rows[0]["train_flow"]  # the warp learns the logged motion
    # the discriminator neither collapses nor wins outright: real and fake logits differ, losses stay finite
    assert np.mean([r["train_d_real"] - r["train_d_fake"] for r in rows]) > 0.05
    assert all(0 < r["train_d"] < 4 for r in rows)
    for name in ("config.yaml", "fidelity.json", "checkpoints/generator.safetensors", "checkpoints/generator.json",
                 "checkpoints/trainer.pt"):
        assert (gan_run / name).exists(), name
    assert any((gan_run / "tensorboard").iterdir())


def test_predictions_have_the_right_shape_and_use_the_action(gan_run: Path, quad_dataset: Path) -> None:
    model = WorldModel.load(gan_run)
    data = load_transitions(quad_dataset)
    b = data.batch(np.arange(len(data)))
    images, states = model.predict(b["image"], b["state"], b["action"], seed=0, previous_actions=b["previous_action"])
    assert images.shape == b["image"].shape and images.dtype == np.uint8
    assert states.shape == b["state"].shape and np.isfinite(states).all()
    # The motion follows the stick: with the actions zeroed the next frames and states are worse.
    zeroed_images, zeroed = model.predict(b["image"], b["state"], np.zeros_like(b["action"]), seed=0,
                                          previous_actions=np.zeros_like(b["previous_action"]))
    frame_error = np.mean((images.astype(float) - b["next_image"]) ** 2)
    assert frame_error < 0.8 * np.mean((zeroed_images.astype(float) - b["next_image"]) ** 2)
    assert np.sqrt(np.mean((states - b["next_state"]) ** 2)) < np.sqrt(np.mean((zeroed - b["next_state"]) ** 2))


def test_checkpoint_round_trip_and_damage(gan_run: Path, quad_dataset: Path, tmp_path: Path) -> None:
    data = load_transitions(quad_dataset)
    b = data.batch(np.arange(8))
    model = WorldModel.load(gan_run)
    model.save(tmp_path / "copy.safetensors")
    again = WorldModel.load(tmp_path / "copy.safetensors")
    for m in (model, again):
        m.generator.eval()
    first = model.predict(b["image"], b["state"], b["action"], seed=3, previous_actions=b["previous_action"])
    second = again.predict(b["image"], b["state"], b["action"], seed=3, previous_actions=b["previous_action"])
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes((tmp_path / "copy.safetensors").read_bytes()[:5000])
    (tmp_path / "broken.json").write_text((tmp_path / "copy.json").read_text())
    with pytest.raises(BadInputError, match="cannot load world-model weights"):
        WorldModel.load(broken)
    sidecar = json.loads((tmp_path / "copy.json").read_text())
    sidecar["architecture"]["width"] = 24
    (tmp_path / "copy.json").write_text(json.dumps(sidecar))
    with pytest.raises(BadInputError, match="world-model weights do not fit its sidecar's architecture"):
        WorldModel.load(tmp_path / "copy.safetensors")
    sidecar["architecture"]["width"], sidecar["format_version"] = 16, 1
    (tmp_path / "copy.json").write_text(json.dumps(sidecar))
    with pytest.raises(BadInputError, match="format 1; this version reads format 6"):
        WorldModel.load(tmp_path / "copy.safetensors")
    with pytest.raises(BadInputError, match="no world-model checkpoint"):
        WorldModel.load(tmp_path / "nothing")


def test_imagined_rollouts_are_batched_and_labelled(gan_run: Path, quad_dataset: Path) -> None:
    model = WorldModel.load(gan_run)
    data = load_transitions(quad_dataset)
    b = data.batch(np.arange(6))

    def policy(images: np.ndarray, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return np.tile([0.0, 0.5, 0.0, 0.0], (len(images), 1))

    out = model.imagine(b["image"], b["state"], b["desired_goal"], policy, horizon=3,
                        previous_actions=b["previous_action"])
    assert len(out["image"]) <= 18 and set(out["step"]) <= {0, 1, 2}
    assert out["next_image"].shape[1:] == b["image"].shape[1:]
    assert out["achieved_goal"].shape[1] == 4 and set(np.unique(out["reward"])) <= {0.0, 1.0}
    # a rollout's next frame is the following step's frame
    first = (out["rollout"] == 0) & (out["step"] == 0)
    second = (out["rollout"] == 0) & (out["step"] == 1)
    if second.any():
        assert np.array_equal(out["next_image"][first][0], out["image"][second][0])


def test_previous_actions_are_the_logged_ones_and_zero_at_episode_starts(quad_dataset: Path) -> None:
    data = load_transitions(quad_dataset)
    frames = np.arange(len(data.images))
    before = data.previous_actions(frames)
    starts = np.r_[True, data.episode_index[1:] != data.episode_index[:-1]]
    assert starts.sum() >= 2 and np.all(before[starts] == 0)
    assert np.array_equal(before[~starts], data.actions[frames[~starts] - 1])
    assert np.array_equal(data.batch(np.arange(5))["previous_action"], before[data.index[:5]])


def test_a_previous_action_model_uses_it_saves_it_and_rolls_out_with_its_own_actions(tmp_path: Path) -> None:
    import torch

    from train.world_model import Normaliser

    arch = Architecture(image_size=CUR.shape[1], width=8, previous_action=True)
    torch.manual_seed(0)
    G = Generator(arch)
    with torch.no_grad():  # the homography starts as the identity whatever the inputs: make it depend on them
        G.camera_head[-1].weight.normal_(0, 0.05)
    model = WorldModel(G, Normaliser(np.zeros(6, np.float32), np.ones(6, np.float32)))
    rng = np.random.default_rng(0)
    images, states = CUR[:4], rng.normal(size=(4, 6)).astype(np.float32)
    action, before = np.tile([0.0, 0.5, 0.0, 0.0], (4, 1)), np.tile([0.5, 0.0, 0.0, 0.0], (4, 1))
    with pytest.raises(ValueError, match="previous action"):
        model.predict(images, states, action, seed=0)
    moved, _ = model.predict(images, states, action, seed=0, previous_actions=before)
    other, _ = model.predict(images, states, action, seed=0, previous_actions=np.zeros_like(before))
    assert np.abs(moved.astype(int) - other).mean() > 0.5  # the previous action changes the prediction

    model.save(tmp_path / "g.safetensors")
    again = WorldModel.load(tmp_path / "g.safetensors")
    assert again.arch.previous_action
    assert np.array_equal(again.predict(images, states, action, seed=0, previous_actions=before)[0], moved)

    actions = iter([action, -action])
    out = model.imagine(images, states, np.zeros((4, 4), np.float32), lambda *_: next(actions), horizon=2,
                        seed=5, previous_actions=before)
    second = out["step"] == 1
    expected, _ = model.predict(out["image"][second], out["state"][second], -action[: second.sum()], seed=6,
                                previous_actions=action[: second.sum()])
    assert second.any() and np.array_equal(out["next_image"][second], expected)


def test_learning_rate_holds_then_falls_linearly_to_zero() -> None:
    from mghdata.errors import BadArgumentError
    from train.gan import learning_rate

    cfg = GanConfig(dataset="-", output="-", lr=1e-3, decay_after=0.5)
    assert learning_rate(cfg, 0.0) == learning_rate(cfg, 0.5) == 1e-3
    assert learning_rate(cfg, 0.75) == pytest.approx(5e-4) and learning_rate(cfg, 1.0) == 0.0
    assert learning_rate(GanConfig(dataset="-", output="-", lr=1e-3, decay_after=1.0), 0.99) == 1e-3  # constant
    with pytest.raises(BadArgumentError, match="decay.after"):
        GanConfig(dataset="-", output="-", decay_after=1.5)


def test_online_updates_of_a_decayed_run_learn_at_the_full_rate(quad_dataset: Path, tmp_path: Path) -> None:
    """A run whose learning rate fell to 0 still learns from the new data MGH gives it."""
    import torch

    from train.gan import OnlineGan

    cfg = GanConfig(dataset=str(quad_dataset), output=str(tmp_path / "run"), model="gan", epochs=1, batch_size=16,
                    width=8, eval_pairs=8, decay_after=0.0)
    train(cfg, progress=False)
    saved = torch.load(tmp_path / "run" / "checkpoints" / "trainer.pt", weights_only=True)
    assert saved["opt_g"]["param_groups"][0]["lr"] < 0.1 * cfg.lr
    model = WorldModel.load(tmp_path / "run")
    online = OnlineGan(tmp_path / "run", model)
    assert online.opt_g.param_groups[0]["lr"] == online.opt_d.param_groups[0]["lr"] == cfg.lr
    assert online.opt_g.param_groups[1]["lr"] == cfg.lr * cfg.camera_lr_scale  # the camera head's own rate
    before = [p.detach().clone() for p in model.generator.parameters()]
    online.update(load_transitions(quad_dataset), np.arange(16))
    assert any(not torch.equal(a, b) for a, b in zip(before, model.generator.parameters()))


def test_resume_continues_the_run(quad_dataset: Path, tmp_path: Path) -> None:
    cfg = GanConfig(dataset=str(quad_dataset), output=str(tmp_path / "run"), model="mse", epochs=1, batch_size=16,
                    width=8, eval_pairs=8)
    train(cfg, progress=False)
    cfg.epochs = 2
    train(cfg, resume=True, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    cfg.epochs, cfg.camera_lr_scale = 3, 1.0  # one parameter group where the checkpoint has two
    with pytest.raises(BadInputError, match="cannot be resumed with this configuration"):
        train(cfg, resume=True, progress=False)


def test_cli_trains_and_reports(capsys: pytest.CaptureFixture, quad_dataset: Path, tmp_path: Path) -> None:
    from mghdata.cli import main

    def run(*args: str) -> int:
        sys.argv = ["mghdata", *args]
        with pytest.raises(SystemExit) as exit_info:
            main()
        return exit_info.value.code

    config = tmp_path / "gan.yaml"
    config.write_text("width: 8\nbatch_size: 16\neval_pairs: 8\n")
    assert run("train", "gan", "--dataset", str(quad_dataset), "--model", "mse", "--steps", "1",
               "--config", str(config), "-o", str(tmp_path / "run")) == 0
    assert run("eval", "homography", "--world-model", str(tmp_path / "run"), "--dataset", str(quad_dataset),
               "--pairs", "16", "-o", str(tmp_path / "report")) == 0
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert (tmp_path / "report" / "report.html").exists() and (tmp_path / "report" / "frames.png").exists()
    assert set(metrics["references"]) == {"no_motion", "optical_flow_warp"}
    figures = next(iter(metrics["models"].values()))
    h = figures["homography"]
    assert h["pairs"] == 16 == h["scored"] + h["generated_failed"] + h["real_unscorable"]
    capsys.readouterr()
    assert run("eval", "homography", "--dataset", str(quad_dataset), "-o", str(tmp_path / "r2")) == 1
    assert "--world-model" in capsys.readouterr().err


def test_model_and_dataset_of_different_frame_sizes_is_a_clear_error(gan_run: Path, sim_log: Path,
                                                                      tmp_path: Path) -> None:
    from eval.world_model import eval_homography
    from mghdata.lerobot.bridge import mcap_to_lerobot

    mcap_to_lerobot(sim_log, tmp_path / "ds16", image_size=16, progress=False)
    with pytest.raises(BadInputError, match="16x16 frames but the world model"):
        eval_homography([gan_run], tmp_path / "ds16", tmp_path / "report")
    assert not (tmp_path / "report").exists()


def test_reference_errors_put_the_metric_on_a_scale(sim_log: Path, tmp_path: Path) -> None:
    from eval.world_model import references
    from mghdata.lerobot.bridge import mcap_to_lerobot

    mcap_to_lerobot(sim_log, tmp_path / "ds64", image_size=64, progress=False)
    refs = references(load_transitions(tmp_path / "ds64"), pairs=40)
    for ref in refs.values():
        assert ref["pairs"] == 40 == ref["scored"] + ref["generated_failed"] + ref["real_unscorable"]
    # warping by the logged motion explains the pair far better than assuming nothing moves
    assert refs["optical_flow_warp"]["error_mean"] < refs["no_motion"]["error_mean"] - 0.2
