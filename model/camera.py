"""Cameras for training and for reading real video: random views around a mocap clip, the
pinhole projection, and the mapping between pixels and normalised image coordinates.

Camera frame (network frame): X right, Y up, Z toward the viewer; the camera looks down -Z,
so a visible point has depth d = -z > 0. Normalised image coordinates are (u, v) = (x, y) / d
(focal length 1, as in the paper, section 3.2); pixels are px = cx + f*u, py = cy - f*v
(image y grows downward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from . import quaternion as Q


@dataclass(frozen=True)
class CameraRanges:
    """Ranges of the random training camera. Angles in degrees, depth in skeleton units
    (mean bone length = 1, so a 1.75 m person is about 7 units tall)."""

    elevation: tuple[float, float] = (-10.0, 30.0)  # camera above the subject looks down
    roll_std: float = 4.0
    depth: tuple[float, float] = (14.0, 60.0)  # ~3.5 m to ~15 m for a 1.75 m person
    focal_scale: tuple[float, float] = (0.8, 1.25)  # error of the assumed focal length
    # > 0: roll uniform in +-roll_uniform degrees instead of Gaussian with roll_std.
    roll_uniform: float = 0.0
    # Where the subject's clip centre lands in the image, normalised coordinates: uniform in
    # +-off_centre[0] horizontally and +-off_centre[1] vertically ((0, 0): on the optical axis).
    off_centre: tuple[float, float] = (0.0, 0.0)


# What people really film with (issue 18): floor level up to a ceiling mount looking down
# about 60 degrees, +-15 degrees of roll, and the subject anywhere in a 16:9 frame whose focal
# length is the image diagonal (|u| <= 0.4, |v| <= 0.22 of the focal length at the frame edge).
WIDE_CAMERAS = CameraRanges(elevation=(-20.0, 60.0), roll_uniform=15.0, off_centre=(0.35, 0.18))

# The high half of those: a camera looking down 20-60 degrees, for a network that only sees
# clips whose estimated pitch lies above the default training cameras' top (30 degrees,
# `model.view_experts`); the 10 degrees below that cover the gravity estimate's error.
HIGH_CAMERAS = replace(WIDE_CAMERAS, elevation=(20.0, 60.0))


def _axis_angle_quat(axis: tuple[float, float, float], angle: torch.Tensor) -> torch.Tensor:
    half = 0.5 * angle
    q = torch.zeros(angle.shape + (4,), dtype=angle.dtype)
    q[..., 0] = torch.cos(half)
    for i, a in enumerate(axis):
        q[..., i + 1] = a * torch.sin(half)
    return q


def random_view_rotation(batch: int, ranges: CameraRanges, generator: torch.Generator) -> torch.Tensor:
    """World -> camera rotations `(B, 4)`: yaw over the full circle, then elevation and roll."""
    u = torch.rand(batch, 3, generator=generator)
    yaw = u[:, 0] * 2 * math.pi
    lo, hi = ranges.elevation
    # A camera looking down at the subject sees the world tilted toward it: rotate about +X.
    pitch = torch.deg2rad(lo + (hi - lo) * u[:, 1])
    if ranges.roll_uniform > 0:
        roll = torch.deg2rad((2.0 * torch.rand(batch, generator=generator) - 1.0) * ranges.roll_uniform)
    else:
        roll = torch.deg2rad(torch.randn(batch, generator=generator) * ranges.roll_std)
    q_yaw = _axis_angle_quat((0.0, 1.0, 0.0), yaw)
    q_pitch = _axis_angle_quat((1.0, 0.0, 0.0), pitch)
    q_roll = _axis_angle_quat((0.0, 0.0, 1.0), roll)
    return Q.qmul(q_roll, Q.qmul(q_pitch, q_yaw))


def random_off_centre_rotation(batch: int, ranges: CameraRanges, generator: torch.Generator) -> torch.Tensor | None:
    """Camera rotations `(B, 4)` that move the optical-axis point to a random image position
    within `ranges.off_centre` (normalised coordinates), or None when the range is zero (no
    random numbers are drawn then, so on-axis sampling streams stay as they were)."""
    if ranges.off_centre[0] <= 0 and ranges.off_centre[1] <= 0:
        return None
    u = (2.0 * torch.rand(batch, 2, generator=generator) - 1.0) * torch.tensor(ranges.off_centre)
    ray = torch.cat([u, -torch.ones(batch, 1)], dim=-1)
    mats = np.stack([look_at_matrix(r) for r in ray.numpy().astype(np.float64)])
    # M maps on-axis camera coordinates onto the off-axis ones: p_off = M p_on puts the
    # point (0, 0, -d) on the ray.
    return torch.tensor(Q.from_scipy(Rotation.from_matrix(mats), (batch,)), dtype=torch.float32)


def look_at_matrix(ray: np.ndarray) -> np.ndarray:
    """`(3, 3)` rotation R taking the optical axis (0, 0, -1) onto the direction `ray (3,)` by
    the shortest arc (no twist about the ray). A camera whose frame is R^T of this one looks
    straight at `ray`: points map as p_virtual = R^T p, and back as p = R p_virtual."""
    a = np.array([0.0, 0.0, -1.0])
    b = np.asarray(ray, dtype=np.float64)
    b = b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)  # Rodrigues


def rotate_normalised(uv: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Normalised image coordinates `(..., 2)` seen by a camera rotated about its centre:
    the ray (u, v, -1) becomes `rotation @ ray`, re-projected. A pure rotation of the camera is
    this homography of the image, so keypoints can be moved to a virtual camera exactly."""
    uv = np.asarray(uv, dtype=np.float64)
    rays = np.concatenate([uv, -np.ones(uv.shape[:-1] + (1,))], axis=-1) @ np.asarray(rotation).T
    depth = np.maximum(-rays[..., 2], 1e-6)
    return rays[..., :2] / depth[..., None]


def roll_levelling_turn(up: np.ndarray, keep_deg: float = 0.0) -> np.ndarray:
    """`(3, 3)` rotation M about the optical axis (Z) such that a virtual camera with
    p_virtual = M^T p sees world up `up (3,)` (camera frame) with at most `keep_deg` degrees of
    roll (0: none; a roll within +-keep_deg is left as it is) and its pitch unchanged. As for
    `rectify_to_subject`, p_real = M p_virtual.

    A turn about the optical axis keeps the image centre where it is (a performer on the axis
    stays on it), so unlike a turn in pitch it leaves the view inside MotioNet's training
    cameras (roll ~4 degrees, performer on the axis) whatever the real camera's roll."""
    ux, uy = float(up[0]), float(up[1])
    # The roll is -atan2(ux, uy) (`pitch_roll_deg`); M^T = R_z(g) adds g to it.
    roll = -math.atan2(ux, uy)
    keep = math.radians(max(float(keep_deg), 0.0))
    g = -(roll - max(-keep, min(keep, roll)))
    if g == 0.0:
        return np.eye(3)
    c, s = math.cos(g), math.sin(g)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def up_in_camera(q_world_to_camera: torch.Tensor) -> torch.Tensor:
    """World up (+Y) expressed in the camera frame, `(..., 3)` unit vectors, for world ->
    camera rotations `(..., 4)`."""
    up = torch.zeros(q_world_to_camera.shape[:-1] + (3,), dtype=q_world_to_camera.dtype)
    up[..., 1] = 1.0
    return Q.qrotate(q_world_to_camera, up)


def pitch_roll_deg(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera pitch and roll in degrees from world up in the camera frame `up (..., 3)`.

    pitch > 0: the camera looks down (its view axis -Z points below the horizon, so world up
    leans toward +Z: up_z = sin(pitch)); roll: the camera's turn about its view axis, with
    up_x = -cos(pitch) sin(roll), up_y = cos(pitch) cos(roll). The inverse of the pitch and
    roll of `random_view_rotation`."""
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    pitch = np.degrees(np.arcsin(np.clip(up[..., 2], -1.0, 1.0)))
    roll = np.degrees(np.arctan2(-up[..., 0], up[..., 1])) + 0.0  # + 0.0: no "-0.0" in reports
    return pitch, roll


def up_from_pitch_roll(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """World up `(3,)` in the camera frame of a camera at `pitch_deg` (> 0 looking down) and
    `roll_deg`: the inverse of `pitch_roll_deg`, (-cos p sin r, cos p cos r, sin p)."""
    p, r = np.radians(float(pitch_deg)), np.radians(float(roll_deg))
    return np.array([-np.cos(p) * np.sin(r), np.cos(p) * np.cos(r), np.sin(p)]) + 0.0  # + 0.0: no "-0.0"


def project(points: torch.Tensor, min_depth: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised image coordinates `(..., 2)` and depth `(...)` of camera-frame points `(..., 3)`."""
    depth = (-points[..., 2]).clamp_min(min_depth)
    return points[..., :2] / depth[..., None], depth


def pixels_to_normalised(xy: np.ndarray, image_size: tuple[int, int], focal_px: float) -> np.ndarray:
    """Pixels `(..., 2)` -> normalised camera coordinates `(..., 2)` with the principal point at the
    image centre."""
    w, h = image_size
    out = np.empty_like(np.asarray(xy, dtype=np.float64))
    out[..., 0] = (xy[..., 0] - 0.5 * w) / focal_px
    out[..., 1] = -(xy[..., 1] - 0.5 * h) / focal_px
    return out


def normalised_to_pixels(uv: np.ndarray, image_size: tuple[int, int], focal_px: float) -> np.ndarray:
    """Inverse of `pixels_to_normalised`."""
    w, h = image_size
    out = np.empty_like(np.asarray(uv, dtype=np.float64))
    out[..., 0] = uv[..., 0] * focal_px + 0.5 * w
    out[..., 1] = -uv[..., 1] * focal_px + 0.5 * h
    return out


# 35 mm-equivalent focal lengths, as phone and camera makers quote them (a phone's main camera
# "26 mm", its ultra-wide "13 mm", its 3x "77 mm"), relate the focal length to the 36 mm width of a
# full-frame sensor; a video frame keeps the width of the 4:3 photo it is cut from, so its long
# side is those 36 mm. A 26 mm main camera is then 0.72 x the long side, 0.63 x the diagonal of a
# 16:9 frame: read with the default diagonal, such footage lost 3-4 mm of P-MPJPE and 2 degrees
# of world up (bench/RESULTS.md 28), so the summary suggests it.
FULL_FRAME_WIDTH_MM = 36.0
PHONE_MAIN_CAMERA_MM = 26.0


def focal_px_from_35mm(focal_mm: float, image_size: tuple[int, int]) -> float:
    """Focal length in pixels of a lens with 35 mm-equivalent focal length `focal_mm`, for a
    frame of `image_size` (width, height) pixels: focal_mm / 36 x the long side."""
    return float(focal_mm) / FULL_FRAME_WIDTH_MM * float(max(image_size))


def default_focal_px(image_size: tuple[int, int]) -> float:
    """A focal length for footage of unknown intrinsics: the image diagonal (a 53 degree
    diagonal field of view, about a 43 mm full-frame-equivalent lens; phone main cameras are
    24-28 mm equivalent, i.e. 0.6-0.7 x diagonal, and many clips are cropped or zoomed)."""
    w, h = image_size
    return float(math.hypot(w, h))


def rectify_to_subject(uv: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints `uv (T, 17, 2)` (normalised, real camera) as seen by a virtual camera turned
    about its centre to look straight at the performer (the median ray of the root over the
    frames where it is seen), and that turn `M (3, 3)`: p_real = M p_virtual.

    The networks were trained with the performer on the optical axis; off-axis, the same pose
    projects differently (a performer at the top of a wide frame is seen a little from below),
    and a network reading the off-axis keypoints as on-axis ones tilts the whole body. Missing
    joints (confidence 0) stay at 0."""
    uv = np.asarray(uv, dtype=np.float64)
    seen = np.asarray(confidence)[:, 0] > 0
    if not seen.any():
        return uv.copy(), np.eye(3)
    centre = np.median(uv[seen, 0], axis=0)
    turn = look_at_matrix(np.array([centre[0], centre[1], -1.0]))
    out = rotate_normalised(uv, turn.T)
    return np.where((np.asarray(confidence) > 0)[..., None], out, 0.0), turn
