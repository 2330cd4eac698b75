"""QuadRoom simulator: renderer, dynamics, target geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mghdata.quadroom.quad import QuadDynamics, QuadSpec
from mghdata.quadroom.room import CameraSpec, RoomRenderer, rotation_from_rpy
from mghdata.quadroom.target import DESIRED_GOAL, TargetDetector, goal_reached
from mghdata.vehicles.sim import SimConfig, SimQuad

RENDERER = RoomRenderer()
CENTRE = np.array([2.5, 0.0, 1.25])


@pytest.mark.parametrize("yaw_deg,pitch_deg", [(0, 0), (180, 0), (90, 0), (-90, 0), (0, -80), (0, 80)])
def test_every_wall_has_sift_keypoints(yaw_deg: float, pitch_deg: float) -> None:
    # Looking at each of the six faces from the room's centre, SIFT must find plenty to match.
    R = rotation_from_rpy(0.0, np.radians(pitch_deg), np.radians(yaw_deg))
    image = RENDERER.render(CameraSpec(160, 120), CENTRE, R)
    keypoints = cv2.SIFT_create().detect(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), None)
    assert len(keypoints) >= 40


def test_raycast_and_face_warping_render_the_same_room() -> None:
    camera = CameraSpec(64, 64)
    R = rotation_from_rpy(0.03, 0.05, 0.2)
    position = np.array([1.2, 0.3, 1.0])
    raycast = RENDERER._raycast(camera, position, R, level=4).astype(float)
    warped = RENDERER._warp_faces(camera, position, R).astype(float)
    def blur(im: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(im, (5, 5), 1.5)

    assert np.abs(blur(raycast) - blur(warped)).mean() < 12
    # and both differ a lot from a view elsewhere, so the comparison means something
    other = RENDERER._raycast(camera, np.array([3.5, -1.0, 0.5]), R, level=4).astype(float)
    assert np.abs(blur(raycast) - blur(other)).mean() > 25


def test_small_render_matches_a_resized_large_render() -> None:
    # The env renders 64x64 directly; datasets resize camera frames. Same field of view, same picture.
    R = rotation_from_rpy(0.0, 0.0, 0.1)
    position = np.array([1.0, -0.2, 1.3])
    small = RENDERER.render(CameraSpec(64, 64), position, R).astype(float)
    large = cv2.resize(RENDERER.render(CameraSpec(320, 240), position, R), (64, 64), interpolation=cv2.INTER_AREA)
    assert np.abs(cv2.GaussianBlur(small, (5, 5), 1.5) - cv2.GaussianBlur(large.astype(float), (5, 5), 1.5)).mean() < 12


def test_depth_and_true_flow_of_a_sideways_step_facing_the_far_wall() -> None:
    camera, level = CameraSpec(64, 64), rotation_from_rpy(0.0, 0.0, 0.0)
    position = np.array([1.0, 0.0, 1.2])
    depth = RENDERER.depth(camera, position, level)
    assert depth[28:36, 28:36] == pytest.approx(RENDERER.spec.length - 1.0)  # the far wall, straight ahead
    # 0.1 m to the left: the wall's content moves right by fx * 0.1 / depth in the later frame
    flow = RENDERER.backward_flow(camera, (position, level), (position + [0, 0.1, 0], level))
    fx = camera.intrinsics()[0, 0]
    assert flow[0, 28:36, 28:36] == pytest.approx(-fx * 0.1 / 4.0)
    assert np.abs(flow[1, 28:36, 28:36]).max() < 1e-5  # float32 rays


def test_true_flow_warps_a_frame_onto_the_next() -> None:
    camera = CameraSpec(64, 64)
    now = (np.array([1.5, 0.3, 1.1]), rotation_from_rpy(0.05, -0.04, 0.2))
    after = (np.array([1.62, 0.25, 1.14]), rotation_from_rpy(0.02, 0.03, 0.23))
    current, later = RENDERER.render(camera, *now), RENDERER.render(camera, *after).astype(float)
    flow = RENDERER.backward_flow(camera, now, after)
    assert np.hypot(*flow).mean() > 2  # a motion of pixels, not a rounding
    ys, xs = np.mgrid[0:64, 0:64].astype(np.float32)
    warped = cv2.remap(current, xs + flow[0].astype(np.float32), ys + flow[1].astype(np.float32), cv2.INTER_LINEAR)
    inside = (slice(6, -6), slice(6, -6))
    assert np.abs(warped - later)[inside].mean() < 0.25 * np.abs(current.astype(float) - later)[inside].mean()


@pytest.mark.parametrize("size", [(64, 64), (320, 240), (960, 720)])
@pytest.mark.parametrize("distance", [0.72, 1.2, 2.5])
def test_detector_agrees_with_projected_target(size: tuple[int, int], distance: float) -> None:
    camera = CameraSpec(*size)
    position = np.array([5.0 - distance, 0.05, 1.22])
    R = rotation_from_rpy(0.0, 0.0, 0.03)
    truth = RENDERER.project_target(camera, position, R)
    label = TargetDetector().detect(RENDERER.render(camera, position, R))
    if size == (64, 64) and distance > 1.0:
        return  # the marker is a few pixels wide at 64x64 from afar: no detection is expected there
    assert label.visible and truth[0] == 1
    assert np.allclose(label.as_goal()[1:], truth[1:], atol=0.02)


def test_success_pose_is_detected_as_success_at_training_size() -> None:
    camera = CameraSpec(64, 64)
    position, R = np.array([5.0 - 0.68, 0.0, 1.25]), rotation_from_rpy(0, 0, 0)
    goal = TargetDetector().detect(RENDERER.render(camera, position, R)).as_goal()
    assert goal_reached(goal, DESIRED_GOAL)
    assert goal_reached(RENDERER.project_target(camera, position, R), DESIRED_GOAL)
    far = RENDERER.project_target(camera, np.array([2.0, 0.0, 1.25]), R)
    assert far[0] == 1 and not goal_reached(far, DESIRED_GOAL)


def test_velocity_follows_stick_with_first_order_lag() -> None:
    spec = QuadSpec(imu_velocity_noise=0, imu_acceleration_noise=0)
    quad = QuadDynamics(spec, np.random.default_rng(0))
    quad.reset(np.array([1.0, 0.0, 1.0]), yaw=0.0)
    quad.command = np.array([0.0, 1.0, 0.0, 0.0])  # full forward
    quad.advance(spec.velocity_time_constant)
    assert quad.velocity[0] == pytest.approx(spec.max_horizontal_speed * (1 - np.exp(-1)), rel=1e-6)
    quad.advance(5.0)
    assert quad.velocity[0] == pytest.approx(spec.max_horizontal_speed, rel=1e-3)

@pytest.mark.parametrize("yaw_stick,tolerance", [(0.0, 1e-9), (0.5, 2e-3)])
def test_one_long_step_equals_many_short_ones(yaw_stick: float, tolerance: float) -> None:
    # exact in closed form while the heading holds; sub-stepped (so nearly exact) while yawing
    a, b = (QuadDynamics(QuadSpec(), np.random.default_rng(0)) for _ in range(2))
    for q in (a, b):
        q.reset(np.zeros(3), 0.3)
        q.command = np.array([0.4, -0.2, 0.7, yaw_stick])
    a.advance(0.6)
    for _ in range(60):
        b.advance(0.01)
    assert np.allclose(a.position, b.position, atol=tolerance) and np.allclose(a.velocity, b.velocity, atol=tolerance)
    assert a.yaw == pytest.approx(b.yaw)


def test_roll_right_moves_right_and_tilts_the_camera() -> None:
    quad = QuadDynamics(QuadSpec(), np.random.default_rng(0))
    quad.reset(np.array([1.0, 0.0, 1.0]), yaw=0.0)
    quad.command = np.array([1.0, 0.0, 0.0, 0.0])
    quad.advance(0.1)
    roll, pitch, _ = quad.attitude()
    assert quad.velocity[1] < 0  # right is -y in ENU
    assert roll > 0.05 and abs(pitch) < 1e-9


def test_speed_limit_is_the_airframes() -> None:
    with pytest.raises(ValueError):
        QuadSpec(max_horizontal_speed=9.0)


def test_simulator_is_deterministic_for_a_seed() -> None:
    def fly(seed: int) -> tuple[np.ndarray, np.ndarray]:
        sim = SimQuad(SimConfig(camera=CameraSpec(32, 32), camera_fps=5.0))
        sim.start_episode(seed)
        for step in range(10):
            sim.command(np.array([0.2, 0.5, -0.1, 0.0]) * np.cos(step))
            obs = sim.observe()
        return obs.image, obs.state

    (img_a, state_a), (img_b, state_b), (img_c, state_c) = fly(3), fly(3), fly(4)
    assert np.array_equal(img_a, img_b) and np.array_equal(state_a, state_b)
    assert not np.array_equal(state_a, state_c) and not np.array_equal(img_a, img_c)


def test_leaving_the_room_is_a_collision() -> None:
    sim = SimQuad(SimConfig(camera=CameraSpec(16, 16), camera_fps=5.0))
    sim.start_episode(0)
    assert not sim.collided()
    for _ in range(40):
        sim.command(np.array([0.0, 0.0, -1.0, 0.0]))  # down into the floor
        obs = sim.observe()
        if obs.collided:
            break
    assert obs.collided and obs.position[2] < 0.1 + 0.2


def test_camera_frames_per_tick_follow_the_camera_rate() -> None:
    sim = SimQuad(SimConfig(camera=CameraSpec(16, 16), camera_fps=15.0))
    first = sim.start_episode(0)
    obs = sim.observe()
    assert len(obs.frames) == 3
    times = [f.timestamp_ns for f in obs.frames]
    assert times[-1] == obs.timestamp_ns == first.timestamp_ns + 200_000_000
    assert np.allclose(np.diff([first.timestamp_ns, *times]), 200_000_000 / 3, atol=1)
    with pytest.raises(ValueError):
        SimConfig(camera_fps=7.0)


def test_realtime_simulation_keeps_to_the_clock() -> None:
    import time

    sim = SimQuad(SimConfig(camera=CameraSpec(16, 16), camera_fps=5.0, realtime=True))
    sim.start_episode(0)
    start = time.perf_counter()
    for _ in range(3):
        sim.observe()
    assert time.perf_counter() - start >= 0.55  # three 0.2 s ticks: paced, never faster (a busy machine is slower)


def test_detector_works_on_a_real_photograph() -> None:
    # A real camera photo of printed ArUco markers (OpenCV's sample): perspective, blur, uneven light.
    from conftest import shared_data

    bgr = cv2.imread(str(shared_data("markers", "opencv_aruco", "singlemarkersoriginal.jpg")))
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    reference = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    corners, ids, _ = reference.detectMarkers(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    assert ids is not None and len(ids) >= 4
    for quad, marker_id in zip(corners, ids.ravel()):
        label = TargetDetector(cv2.aruco.DICT_6X6_250, int(marker_id)).detect(rgb)
        pts = quad.reshape(4, 2) + 0.5
        assert label.visible
        assert label.cx == pytest.approx(pts[:, 0].mean() / 640, abs=2e-3)
        assert label.size == pytest.approx((pts[:, 1].max() - pts[:, 1].min()) / 480, abs=5e-3)
    assert not TargetDetector(cv2.aruco.DICT_6X6_250, 7).detect(rgb).visible  # absent id
    assert not TargetDetector().detect(rgb).visible  # our 4x4 target is not in the photo
