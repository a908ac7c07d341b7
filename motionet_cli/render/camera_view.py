"""Pinhole cameras for drawing 3D joints into an image: the video's own camera (recovered from
the world alignment) and orbit cameras looking at a point (side view, turntable).

Camera frame as in `model.camera`: X right, Y up, Z toward the viewer, looking down -Z, so a
visible point has depth d = -z > 0 and lands at px = cx + f x / d, py = cy - f y / d (image y
grows downward), principal point at the image centre; the video's camera may bend its image
with the radial distortion the scene's edges showed (`model.lens_distortion`), so that drawn
joints land where the video shows them. Pure numpy, no drawing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NEAR_M = 0.05  # points closer than this in front of the camera are treated as behind it


@dataclass(frozen=True)
class ViewCamera:
    """A pinhole camera in the Y-up world.

    rotation: `(3, 3)` world -> camera rotation (rows: camera X, Y, Z axes in world coordinates).
    position: `(3,)` camera centre in world metres.
    focal_px: focal length in pixels.
    size: image (width, height) in pixels.
    lens_k1: the lens's radial distortion (`lens_distortion.distort`; 0: a pure pinhole).
    """

    rotation: np.ndarray
    position: np.ndarray
    focal_px: float
    size: tuple[int, int]
    lens_k1: float = 0.0

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points `(..., 3)` -> camera-frame points `(..., 3)` metres."""
        return (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points `(..., 3)` -> (pixels `(..., 2)`, depth `(...)` metres).

        Points at depth <= NEAR_M get the pixel of depth NEAR_M; callers that draw lines clip
        them first (`clip_segments`) and mark such joints invisible (`depth > NEAR_M`)."""
        return self.project_camera(self.to_camera(points))

    def project_camera(self, cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points `(..., 3)` -> (pixels `(..., 2)`, depth `(...)`)."""
        depth = -cam[..., 2]
        d = np.maximum(depth, NEAR_M)
        w, h = self.size
        xy = np.empty(cam.shape[:-1] + (2,))
        xy[..., 0] = 0.5 * w + self.focal_px * cam[..., 0] / d
        xy[..., 1] = 0.5 * h - self.focal_px * cam[..., 1] / d
        if self.lens_k1:
            from model.lens_distortion import distort

            xy = distort(xy, self.size, self.lens_k1)
        return xy, depth

    def scaled(self, factor: float) -> "ViewCamera":
        """The same view rendered at `factor` times the resolution (focal and size scale)."""
        w, h = self.size
        return ViewCamera(self.rotation, self.position, self.focal_px * factor,
                          (max(1, round(w * factor)), max(1, round(h * factor))), self.lens_k1)

    @property
    def forward(self) -> np.ndarray:
        """`(3,)` unit viewing direction in world coordinates (camera -Z)."""
        return -self.rotation[2]


def camera_from_alignment(rotation: np.ndarray, translation: np.ndarray, focal_px: float,
                          size: tuple[int, int], lens_k1: float = 0.0) -> ViewCamera:
    """The video's camera in the world frame of `world = R @ camera + t` (the transform
    `model.postprocess.world.to_world` applied): world -> camera is R^T, and the camera centre
    (camera-frame origin) sits at t. `rotation` `(3, 3)`, `translation` `(3,)` metres; `lens_k1`
    the distortion the scene's edges showed, which the motion was read without."""
    R = np.asarray(rotation, dtype=np.float64)
    return ViewCamera(R.T.copy(), np.asarray(translation, dtype=np.float64).copy(), float(focal_px), size,
                      float(lens_k1))


def look_at(eye: np.ndarray, target: np.ndarray, focal_px: float, size: tuple[int, int],
            up: np.ndarray | None = None) -> ViewCamera:
    """A camera at `eye` `(3,)` looking at `target` `(3,)`, rolled so world `up` `(3,)`
    (default +Y) points up in the image."""
    up = np.array([0.0, 1.0, 0.0]) if up is None else np.asarray(up, dtype=np.float64)
    eye = np.asarray(eye, dtype=np.float64)
    back = eye - np.asarray(target, dtype=np.float64)
    z = back / np.linalg.norm(back)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:  # looking straight down/up: any horizontal right axis
        x = np.cross(np.array([0.0, 0.0, 1.0]), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return ViewCamera(np.stack([x, y, z]), eye, float(focal_px), size)


def orbit_camera(target: np.ndarray, yaw_deg: float, elevation_deg: float, distance_m: float,
                 focal_px: float, size: tuple[int, int]) -> ViewCamera:
    """A camera `distance_m` from `target` `(3,)`, looking at it. yaw 0 puts the camera on the
    +Z side (facing a performer who faces +Z), yaw 90 on the +X side (the performer's left);
    elevation > 0 looks down."""
    yaw, el = math.radians(yaw_deg), math.radians(elevation_deg)
    offset = distance_m * np.array([math.sin(yaw) * math.cos(el), math.sin(el), math.cos(yaw) * math.cos(el)])
    return look_at(np.asarray(target, dtype=np.float64) + offset, target, focal_px, size)


def yaw_of_camera(camera: ViewCamera) -> float:
    """Orbit yaw (degrees, as in `orbit_camera`) of the side a camera looks from."""
    back = -camera.forward
    return math.degrees(math.atan2(back[0], back[2]))


def fit_distance(extent_m: float, focal_px: float, image_px: int, fill: float = 0.8) -> float:
    """Distance at which an object `extent_m` across covers `fill` of `image_px` pixels."""
    return focal_px * extent_m / (fill * image_px)


def clip_segments(camera: ViewCamera, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip world segments `a`, `b` `(N, 3)` to the part in front of the near plane and project.

    Returns (pixels of a `(N, 2)`, pixels of b `(N, 2)`, keep `(N,)` bool): segments wholly
    behind the camera are dropped; a segment crossing the plane is cut where it crosses (a
    plain projection would fling that end across the image)."""
    ca, cb = camera.to_camera(a), camera.to_camera(b)
    da, db = -ca[:, 2], -cb[:, 2]
    keep = (da > NEAR_M) | (db > NEAR_M)
    # Parameter along a->b where depth = NEAR_M (only used where exactly one end is behind).
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip((NEAR_M - da) / (db - da), 0.0, 1.0)[:, None]
    cut = ca + s * (cb - ca)
    ca = np.where((da <= NEAR_M)[:, None], cut, ca)
    cb = np.where((db <= NEAR_M)[:, None], cut, cb)
    pa, _ = camera.project_camera(ca)
    pb, _ = camera.project_camera(cb)
    return pa, pb, keep
