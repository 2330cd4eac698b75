"""The QuadRoom: the paper's 3 m x 5 m x 2.5 m flight room, textured, with the target.

World frame ENU with the origin on the floor at the middle of the start wall:
``x`` runs the 5 m length towards the target wall, ``y`` the 3 m width (left
positive), ``z`` up. Every wall carries a procedurally drawn poster texture so
that SIFT finds keypoints on each of them; the far wall carries the target marker.

Rendering exploits that the room is six planes: a textured plane seen by a pinhole
camera is a homography of its texture, so a frame is at most five
``cv2.warpPerspective`` calls composited through the faces' projected polygons,
instead of a ray cast per pixel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from mghdata.quadroom.target import marker_image

# Texture detail per metre for each pyramid level; the renderer picks the level
# whose detail best matches the pixels a metre covers at ~1.5 m, which avoids aliasing.
_TEXTURE_LEVELS_PX_PER_M = (320.0, 160.0, 80.0, 40.0, 20.0)


@dataclass(frozen=True)
class RoomSpec:
    """Room and target geometry in metres (defaults from the paper, §5.2.2)."""

    length: float = 5.0
    width: float = 3.0
    height: float = 2.5
    target_size: float = 0.8
    """Side of the target marker's black square."""
    target_center_height: float = 1.25
    target_center_y: float = 0.0
    texture_seed: int = 7
    """Seed of the wall posters: the same seed always draws the same room."""


@dataclass
class _Face:
    origin: np.ndarray  # world point of texture pixel (0, 0)
    u: np.ndarray  # world direction of texture +column, unit
    v: np.ndarray  # world direction of texture +row, unit
    extent: tuple[float, float]  # metres along u, v
    textures: list[np.ndarray] = field(default_factory=list)  # one per pyramid level

    def corners(self) -> np.ndarray:
        eu, ev = self.extent
        o, u, v = self.origin, self.u, self.v
        return np.stack([o, o + eu * u, o + eu * u + ev * v, o + ev * v])


def _poster_texture(rng: np.random.Generator, size_m: tuple[float, float], ppm: float) -> np.ndarray:
    """A wall of random posters, stripes and blobs: rich in corners at every scale."""
    w, h = max(int(size_m[0] * ppm), 8), max(int(size_m[1] * ppm), 8)
    base = rng.integers(60, 200, size=3)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = base
    noise = rng.normal(0, 12, size=(h // 8 + 1, w // 8 + 1, 3))
    img = np.clip(img + cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)
    scale = ppm / 100.0
    for _ in range(int(size_m[0] * size_m[1] * 14)):
        colour = tuple(int(c) for c in rng.integers(0, 256, size=3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = int(rng.uniform(4, 30) * scale) + 1
        kind = rng.integers(0, 4)
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + 2 * s, y + int(1.4 * s)), colour, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), s, colour, -1)
        elif kind == 2:
            pts = (rng.normal(0, s, size=(3, 2)) + (x, y)).astype(np.int32)
            cv2.fillConvexPoly(img, pts, colour)
        else:
            cv2.line(img, (x, y), (x + int(rng.normal(0, 3 * s)), y + int(rng.normal(0, 3 * s))),
                     colour, max(1, s // 4))
    return img


@functools.lru_cache(maxsize=4)
def _build_faces(spec: RoomSpec) -> tuple[_Face, ...]:
    """The six textured faces; cached because drawing the posters takes most of a second."""
    L, W, H = spec.length, spec.width, spec.height
    ex, ey, ez = np.eye(3)
    faces = [
        _Face(np.array([L, W / 2, H]), -ey, -ez, (W, H)),  # far wall (target), seen from inside
        _Face(np.array([0, -W / 2, H]), ey, -ez, (W, H)),  # start wall
        _Face(np.array([0, W / 2, H]), ex, -ez, (L, H)),  # left wall
        _Face(np.array([L, -W / 2, H]), -ex, -ez, (L, H)),  # right wall
        _Face(np.array([0, W / 2, 0]), ex, -ey, (L, W)),  # floor
        _Face(np.array([0, -W / 2, H]), ex, ey, (L, W)),  # ceiling
    ]
    rng = np.random.default_rng(spec.texture_seed)
    top = _TEXTURE_LEVELS_PX_PER_M[0]
    for i, face in enumerate(faces):
        tex = _poster_texture(rng, face.extent, top)
        if i == 0:
            _paste_target(tex, spec, top)
        face.textures = [tex] + [
            cv2.resize(tex, (max(int(face.extent[0] * p), 2), max(int(face.extent[1] * p), 2)),
                       interpolation=cv2.INTER_AREA)
            for p in _TEXTURE_LEVELS_PX_PER_M[1:]
        ]
    return tuple(faces)


def _paste_target(tex: np.ndarray, spec: RoomSpec, ppm: float) -> None:
    """Draw the marker (with its white quiet zone) on the far-wall texture."""
    margin = 0.125
    panel_m = spec.target_size * (1 + 2 * margin)
    panel_px = int(round(panel_m * ppm))
    panel = marker_image(panel_px, margin)
    # Far-wall texture column runs along -y from y = +W/2, row runs down from z = H.
    col = int(round((spec.width / 2 - spec.target_center_y - panel_m / 2) * ppm))
    row = int(round((spec.height - spec.target_center_height - panel_m / 2) * ppm))
    tex[row:row + panel_px, col:col + panel_px] = panel


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera fixed to the body looking forward (the Tello's).

    The field of view is the sensor's whatever the output size, so a 64x64 render
    equals a 960x720 frame resized to 64x64 (as ``convert`` does), squashing included.
    """

    width: int = 64
    height: int = 64
    hfov_deg: float = 82.6
    """Horizontal field of view (the RMTT's 82.6°, §5.2.1)."""
    sensor_aspect: float = 4 / 3
    """Width over height of the native sensor (960x720)."""

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"camera size {self.width}x{self.height} is too small (minimum 8x8)")

    def intrinsics(self) -> np.ndarray:
        tan_h = np.tan(np.radians(self.hfov_deg) / 2)
        fx = self.width / 2 / tan_h
        fy = self.height / 2 / (tan_h / self.sensor_aspect)
        return np.array([[fx, 0, self.width / 2], [0, fy, self.height / 2], [0, 0, 1.0]])


# Body FLU (forward, left, up) -> optical (right, down, forward).
_BODY_TO_OPTICAL = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], dtype=float)
_NEAR_PLANE = 1e-2
_RAYCAST_MAX_PIXELS = 128 * 128


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-from-body rotation for ZYX (yaw, pitch, roll) Euler angles in radians."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


class RoomRenderer:
    """Renders the room for a camera pose; also projects the target analytically.

    Not thread-safe to share across threads mid-render; cheap to create (textures are cached).
    """

    def __init__(self, spec: RoomSpec = RoomSpec()) -> None:
        self.spec = spec
        self.faces = _build_faces(spec)
        self._corners = np.stack([f.corners() for f in self.faces])  # (6, 4, 3)
        self._origins = np.stack([f.origin for f in self.faces])  # (6, 3)
        self._uv = np.stack([np.column_stack([f.u, f.v]) for f in self.faces])  # (6, 3, 2)
        self._box_lo = np.array([[0.0], [-spec.width / 2], [0.0]], np.float32)
        self._box_hi = np.array([[spec.length], [spec.width / 2], [spec.height]], np.float32)
        # Face hit by a ray leaving along axis a (x, y, z) towards its low (0) / high (1) side: [2a + side].
        self._face_of_axis_flat = np.array([1, 0, 3, 2, 4, 5])
        # Each face's texture (u, v) as sign * world[axis] + shift, for the ray caster; rows u, v.
        self._tex_axis = np.array([[int(np.argmax(np.abs(getattr(f, k)))) for f in self.faces] for k in "uv"])
        self._tex_sign = np.array([[getattr(f, k).sum() for f in self.faces] for k in "uv"], np.float32)
        self._tex_shift = np.array([[-getattr(f, k) @ f.origin for f in self.faces] for k in "uv"], np.float32)
        self._cols = np.arange(0)
        self._atlases: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._ray_cache: dict[CameraSpec, np.ndarray] = {}
        s, h, y = spec.target_size / 2, spec.target_center_height, spec.target_center_y
        self.target_corners = np.array(
            [[spec.length, y + s, h + s], [spec.length, y - s, h + s],
             [spec.length, y - s, h - s], [spec.length, y + s, h - s]])

    @staticmethod
    def _world_to_optical(rotation: np.ndarray) -> np.ndarray:
        return _BODY_TO_OPTICAL @ rotation.T

    def render(self, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """An RGB uint8 frame from ``position`` with world-from-body ``rotation``.

        Small frames (training size) are ray cast through a texture atlas in one
        ``cv2.remap``; large ones warp each face, whose cost grows with the faces, not the pixels.
        """
        if camera.width * camera.height <= _RAYCAST_MAX_PIXELS:
            return self._raycast(camera, position, rotation, _texture_level(camera))
        return self._warp_faces(camera, position, rotation)

    def _atlas(self, level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All faces' textures of one level side by side, each with a 1-pixel replicated rim."""
        if level not in self._atlases:
            textures = [cv2.copyMakeBorder(f.textures[level], 1, 1, 1, 1, cv2.BORDER_REPLICATE)
                        for f in self.faces]
            height = max(t.shape[0] for t in textures)
            offsets = np.cumsum([0] + [t.shape[1] for t in textures[:-1]]).astype(np.float32)
            atlas = np.zeros((height, int(offsets[-1]) + textures[-1].shape[1], 3), np.uint8)
            for x, t in zip(offsets.astype(int), textures):
                atlas[:t.shape[0], x:x + t.shape[1]] = t
            limits = np.array([[t.shape[1] - 2 for t in textures], [t.shape[0] - 2 for t in textures]], np.float32)
            self._atlases[level] = (atlas, offsets, limits)
        return self._atlases[level]

    def _rays(self, camera: CameraSpec) -> np.ndarray:
        """Body-frame ray directions of every pixel centre, (3, N), cached per camera."""
        if camera not in self._ray_cache:
            K = camera.intrinsics()
            u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
            optical = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
            self._ray_cache[camera] = np.ascontiguousarray((optical.reshape(-1, 3) @ _BODY_TO_OPTICAL).T,
                                                           dtype=np.float32)
            if len(self._cols) < camera.width * camera.height:
                self._cols = np.arange(camera.width * camera.height)
        return self._ray_cache[camera]

    def _exit_distances(self, rays: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Ray parameter at which each ray (3, N) from ``p`` (3, 1) leaves the box through each axis' planes."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = 1.0 / rays
            # From inside the box each axis has one exit plane ahead: the larger of the two t.
            return np.maximum((self._box_hi - p) * inverse, (self._box_lo - p) * inverse)

    def depth(self, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """The room's depth at every pixel centre (H, W), metres along the optical axis: the ground truth
        that a frame's parallax shows (the target is a texture on the wall, so it has the wall's depth)."""
        rays = rotation.astype(np.float64) @ self._rays(camera)  # optical z = 1: the ray parameter is the depth
        t_axis = self._exit_distances(rays, np.asarray(position, np.float64)[:, None])
        return t_axis.min(axis=0).reshape(camera.height, camera.width)

    def backward_flow(self, camera: CameraSpec, now: tuple[np.ndarray, np.ndarray],
                      after: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """The true optical flow (2, H, W), pixels, of the camera moving from pose ``now`` to pose ``after``
        (each ``(position, world-from-body rotation)``), as ``next(x) = current(x + flow(x))``: where each
        pixel of the later frame was in the earlier one."""
        (p0, r0), (p1, r1) = now, after
        rays = r1 @ self._rays(camera)
        world = np.asarray(p1, float)[:, None] + self.depth(camera, p1, r1).reshape(1, -1) * rays
        optical = self._world_to_optical(r0) @ (world - np.asarray(p0, float)[:, None])
        pixels = (camera.intrinsics() @ optical)[:2] / optical[2]
        u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
        return (pixels - np.stack([u.ravel(), v.ravel()])).reshape(2, camera.height, camera.width)

    def _raycast(self, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray, level: int) -> np.ndarray:
        # Written for numpy's per-call overhead at 4096 pixels: only 1-D gathers (np.take on
        # flat arrays), no argmin over a short axis, no (N, k) fancy indexing.
        ppm = _TEXTURE_LEVELS_PX_PER_M[level]
        atlas, offsets, limits = self._atlas(level)
        rays = rotation.astype(np.float32) @ self._rays(camera)  # (3, N) world directions
        n = rays.shape[1]
        p = position.astype(np.float32)[:, None]
        t_axis = self._exit_distances(rays, p)
        x_or_y = t_axis[1] < t_axis[0]
        axis = np.where(t_axis[2] < np.minimum(t_axis[0], t_axis[1]), 2, x_or_y).astype(np.intp)
        cols = self._cols[:n]
        ahead = np.take(rays, axis * n + cols) > 0  # (axis, pixel) of a flattened (3, N) array
        face = np.take(self._face_of_axis_flat, 2 * axis + ahead)
        hit = p + t_axis.min(axis=0) * rays
        # Faces are axis-aligned: a texture coordinate is one world coordinate, signed and shifted.
        u_axis, v_axis = np.take(self._tex_axis[0], face), np.take(self._tex_axis[1], face)
        tex_u = (np.take(self._tex_sign[0], face) * np.take(hit, u_axis * n + cols)
                 + np.take(self._tex_shift[0], face)) * ppm
        tex_v = (np.take(self._tex_sign[1], face) * np.take(hit, v_axis * n + cols)
                 + np.take(self._tex_shift[1], face)) * ppm
        map_x = np.clip(tex_u, 0, np.take(limits[0], face)) + np.take(offsets, face) + 0.5  # +1 rim, -0.5 centre
        map_y = np.clip(tex_v, 0, np.take(limits[1], face)) + 0.5
        shape = (camera.height, camera.width)
        return cv2.remap(atlas, map_x.reshape(shape), map_y.reshape(shape), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def _warp_faces(self, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        K = camera.intrinsics()
        to_opt = self._world_to_optical(rotation)
        # All 24 corners into the optical frame at once; faces wholly in front project directly.
        corners = (self._corners - position) @ to_opt.T
        in_front = corners[..., 2] > _NEAR_PLANE
        projected = corners @ K.T
        projected = projected[..., :2] / np.where(in_front, projected[..., 2], 1.0)[..., None]
        # Level-0 texel -> world -> image homographies of all faces: K R [u/ppm, v/ppm, o - p].
        A = np.concatenate([self._uv / _TEXTURE_LEVELS_PX_PER_M[0], (self._origins - position)[..., None]], axis=2)
        homographies = K @ to_opt @ A
        # Above VGA, nearest-texel sampling of the matched mip level costs half of bilinear
        # and looks the same once the frame is resized or compressed.
        interpolation = cv2.INTER_NEAREST if camera.width * camera.height > 640 * 480 else cv2.INTER_LINEAR
        out = np.zeros((camera.height, camera.width, 3), np.uint8)
        for index, face in enumerate(self.faces):
            if in_front[index].all():
                poly = projected[index]
            elif in_front[index].any():
                poly = _project_clipped(corners[index], K)
            else:
                continue
            x0, y0 = np.maximum(np.floor(poly.min(axis=0)).astype(int), 0)
            x1, y1 = np.minimum(np.ceil(poly.max(axis=0)).astype(int), (camera.width, camera.height))
            if x1 <= x0 or y1 <= y0:
                continue
            # The faces' polygons tile the image (a convex room seen from inside), so each
            # face is warped over its bounding box and pasted through its polygon, from the
            # mip level that matches its pixels where it is seen (cache-friendly reads).
            level = _mip_level(np.linalg.inv(homographies[index]), (x0 + x1) / 2, (y0 + y1) / 2)
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.fillConvexPoly(mask, np.round((poly - (x0, y0)) * 16).astype(np.int32), 255, shift=4)
            scale = 2.0**level
            H = homographies[index] * [scale, scale, 1.0]
            H[0] -= x0 * H[2]
            H[1] -= y0 * H[2]
            warped = cv2.warpPerspective(face.textures[level], H, (x1 - x0, y1 - y0),
                                         flags=interpolation, borderMode=cv2.BORDER_REPLICATE)
            cv2.copyTo(warped, mask, out[y0:y1, x0:x1])
        return out

    def project_target(self, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Ground-truth achieved goal ``[visible, cx, cy, size]`` of the target marker."""
        cam = (self.target_corners - position) @ self._world_to_optical(rotation).T
        if np.any(cam[:, 2] <= _NEAR_PLANE):
            return np.zeros(4, np.float32)
        pix = (cam @ camera.intrinsics().T)
        pix = pix[:, :2] / pix[:, 2:3]
        inside = (pix[:, 0] >= 0) & (pix[:, 0] < camera.width) & (pix[:, 1] >= 0) & (pix[:, 1] < camera.height)
        if not inside.all():
            return np.zeros(4, np.float32)
        cx, cy = pix.mean(axis=0)
        size = (pix[:, 1].max() - pix[:, 1].min()) / camera.height
        return np.array([1.0, cx / camera.width, cy / camera.height, size], np.float32)


@functools.lru_cache(maxsize=16)
def _texture_level(camera: CameraSpec) -> int:
    """One pyramid level for a whole small frame: texels matching the pixels at ~1.5 m."""
    K = camera.intrinsics()
    focal = min(K[0, 0], K[1, 1])
    return int(np.argmin([abs(np.log(p / (focal / 1.5))) for p in _TEXTURE_LEVELS_PX_PER_M]))


def _mip_level(inverse: np.ndarray, x: float, y: float) -> int:
    """Pyramid level whose texels best match one pixel at image point (x, y)."""
    q = inverse @ (x, y, 1.0)
    if q[2] <= 0:
        return len(_TEXTURE_LEVELS_PX_PER_M) - 1
    texel = q[:2] / q[2]
    jacobian = (inverse[:2, :2] - np.outer(texel, inverse[2, :2])) / q[2]
    texels_per_pixel = np.sqrt(abs(np.linalg.det(jacobian)))
    level = int(np.round(np.log2(max(texels_per_pixel, 1e-9))))
    return min(max(level, 0), len(_TEXTURE_LEVELS_PX_PER_M) - 1)


def _project_clipped(points: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """Clip a convex polygon (optical frame) to the near plane and project it to pixels."""
    clipped = []
    n = len(points)
    for i in range(n):
        a, b = points[i], points[(i + 1) % n]
        a_in, b_in = a[2] > _NEAR_PLANE, b[2] > _NEAR_PLANE
        if a_in:
            clipped.append(a)
        if a_in != b_in:
            t = (_NEAR_PLANE - a[2]) / (b[2] - a[2])
            clipped.append(a + t * (b - a))
    if len(clipped) < 3:
        return None
    pts = np.array(clipped) @ K.T
    return pts[:, :2] / pts[:, 2:3]
