"""Synthetic scenes with known geometry, for testing and benchmarking `model.scene_lines`:
a camera at a known height, pitch and roll over a floor, the scene's vertical edges (posts, door
frames, room corners), its horizontal ones (along two perpendicular walls) and clutter edges at
random angles, projected to pixels with a known focal length. `draw_scene` paints them into an
image, so the whole path (OpenCV's detector included, `detectors.scene_lines`) can be checked
against the truth.

World: Y up, floor at y = 0. Camera frame as everywhere (`model.camera`): X right, Y up, looking
down -Z; world -> camera is R = R_z(roll) R_x(pitch) R_y(yaw), the order of
`camera.random_view_rotation`, so `R @ (0, 1, 0)` is `camera.up_from_pitch_roll(pitch, roll)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from . import camera as C
from .lens_distortion import distort
from .scene_lines import LineSegments


@dataclass(frozen=True)
class SceneCamera:
    """A camera over the floor: pitch > 0 looks down, degrees; height in metres; focal in pixels."""

    pitch_deg: float
    roll_deg: float
    yaw_deg: float = 0.0
    height_m: float = 1.5
    focal_px: float = 1469.0
    image_size: tuple[int, int] = (1280, 720)

    def rotation(self) -> np.ndarray:
        """`(3, 3)` world -> camera."""
        rz = Rotation.from_euler("z", self.roll_deg, degrees=True)
        rx = Rotation.from_euler("x", self.pitch_deg, degrees=True)
        ry = Rotation.from_euler("y", self.yaw_deg, degrees=True)
        return (rz * rx * ry).as_matrix()

    def up(self) -> np.ndarray:
        """`(3,)` world up in the camera frame."""
        return self.rotation() @ np.array([0.0, 1.0, 0.0])


def _project_segment(cam: SceneCamera, a: np.ndarray, b: np.ndarray, samples: int = 64) -> np.ndarray | None:
    """Pixel ends `(2, 2)` of the longest visible run of the world segment a-b (in front of the
    camera and inside the image), or None."""
    r = cam.rotation()
    centre = np.array([0.0, cam.height_m, 0.0])
    t = np.linspace(0.0, 1.0, samples)
    pts = (a[None] + t[:, None] * (b - a)[None] - centre) @ r.T  # (S, 3) camera frame
    ok = pts[:, 2] < -0.2
    uv = pts[:, :2] / np.maximum(-pts[:, 2:3], 1e-9)
    px = C.normalised_to_pixels(uv, cam.image_size, cam.focal_px)
    w, h = cam.image_size
    ok &= (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    best, start, run = (0, 0), None, 0
    for i, good in enumerate(np.append(ok, False)):
        if good and start is None:
            start = i
        elif not good and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    if best[1] - best[0] < 2:
        return None
    return np.stack([px[best[0]], px[best[1] - 1]])


def scene_segments(cam: SceneCamera, rng: np.random.Generator, verticals: int = 12, horizontals: int = 12,
                   clutter: int = 20, noise_px: float = 0.5, min_length_px: float = 30.0,
                   frame: int = 0, sloped: int = 0, slope_deg: float = 30.0) -> LineSegments:
    """Edges of a random scene seen by `cam`: `verticals` posts through points seen
    1-12 m away
    (reaching 0.2-1.5 m below them, not under the floor, and above), `horizontals` edges
    0.5-3 m long along the world X and Z axes through such points, and
    `clutter` image segments at random angles (foliage, shadows, the performer's clothes), and
    `sloped` edges 1-3 m long rising at `slope_deg` along the world X axis (a roof line, a stair
    rail: parallel, but not horizontal), each end moved by Gaussian `noise_px`. Only edges at
    least `min_length_px` long are kept."""
    r, centre = cam.rotation(), np.array([0.0, cam.height_m, 0.0])
    w, h = cam.image_size
    ends = []

    def point_in_view() -> np.ndarray | None:
        """A world point seen at a random pixel, 1-12 m along its ray and above the floor (None
        after 20 tries: a camera that sees only floor)."""
        for _ in range(20):
            uv = C.pixels_to_normalised(rng.uniform([0, 0], [w, h]), cam.image_size, cam.focal_px)
            ray = r.T @ np.array([uv[0], uv[1], -1.0])
            p = centre + ray / np.linalg.norm(ray) * rng.uniform(1.0, 12.0)
            if p[1] >= 0.0:
                return p
        return None

    for _ in range(verticals):
        p = point_in_view()
        if p is None:
            continue
        below, above = min(p[1], rng.uniform(0.2, 1.5)), rng.uniform(0.2, 1.5)
        seg = _project_segment(cam, p - [0, below, 0], p + [0, above, 0])
        if seg is not None:
            ends.append(seg)
    for _ in range(horizontals):
        p = point_in_view()
        if p is None:
            continue
        axis = np.array([1.0, 0.0, 0.0]) if rng.random() < 0.5 else np.array([0.0, 0.0, 1.0])
        length = rng.uniform(0.5, 3.0)
        seg = _project_segment(cam, p - axis * length / 2, p + axis * length / 2)
        if seg is not None:
            ends.append(seg)
    for _ in range(clutter):
        ang, half = rng.uniform(0, np.pi), rng.uniform(15, 120)
        d = np.abs(np.array([np.cos(ang), np.sin(ang)]) * half)
        c = rng.uniform(d, np.array([w - 1, h - 1]) - d)  # the whole edge inside the image
        d = np.array([np.cos(ang), np.sin(ang)]) * half
        ends.append(np.stack([c - d, c + d]))
    rise = np.array([np.cos(np.radians(slope_deg)), np.sin(np.radians(slope_deg)), 0.0])
    for _ in range(sloped):
        p = point_in_view()
        if p is None:
            continue
        length = rng.uniform(1.0, 3.0)
        seg = _project_segment(cam, p - rise * length / 2, p + rise * length / 2)
        if seg is not None:
            ends.append(seg)
    e = np.array(ends, dtype=np.float64).reshape(-1, 2, 2)
    e = e + rng.normal(0.0, noise_px, e.shape)
    e = e[np.linalg.norm(e[:, 1] - e[:, 0], axis=-1) >= min_length_px]
    return LineSegments(endpoints=e, frames=np.full(e.shape[0], frame), image_size=cam.image_size, frames_read=1)


def fixed_camera_frames(cam: SceneCamera, rng: np.random.Generator, frames: int = 8, noise_px: float = 0.5,
                        **scene: int) -> LineSegments:
    """`frames` frames of one random scene (`scene_segments` with `scene`'s counts) seen by a
    fixed camera: the same edges in every frame, each frame with its own Gaussian `noise_px` on
    the ends, as a detector finds them again and again in a still shot."""
    base = scene_segments(cam, rng, noise_px=0.0, **scene)
    return merge([LineSegments(base.endpoints + rng.normal(0.0, noise_px, base.endpoints.shape),
                               np.full(base.count, k), base.image_size, 1) for k in range(frames)])


def bent_pieces(segments: LineSegments, k1: float, piece_px: float = 60.0) -> LineSegments:
    """What a line detector returns for `segments` seen through a lens with radial distortion
    `k1` (`lens_distortion.distort`): each edge, now a curve, as a chain of straight pieces of
    about `piece_px`, end to end, each piece's ends on the curve. k1 = 0: `segments` unchanged.
    Lets a benchmark hand the predictor a bent scene without drawing and detecting it."""
    if k1 == 0.0 or segments.count == 0:
        return segments
    ends, frames = [], []
    for (a, b), f in zip(segments.endpoints, segments.frames):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / piece_px)))
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        curve = distort(a + t * (b - a), segments.image_size, k1)  # (n + 1, 2)
        ends.append(np.stack([curve[:-1], curve[1:]], axis=1))
        frames.append(np.full(n, f))
    return LineSegments(np.concatenate(ends), np.concatenate(frames), segments.image_size, segments.frames_read)


def merge(parts: list[LineSegments]) -> LineSegments:
    """One `LineSegments` of several frames' (each keeps its `frames`; `frames_read` adds up)."""
    return LineSegments(endpoints=np.concatenate([p.endpoints for p in parts]),
                        frames=np.concatenate([p.frames for p in parts]), image_size=parts[0].image_size,
                        frames_read=sum(p.frames_read for p in parts))


def draw_scene(segments: LineSegments, background: int = 90, thickness: int = 3,
               distortion_k1: float = 0.0) -> np.ndarray:
    """A BGR `uint8` image `(h, w, 3)` of the edges, dark on a flat grey, antialiased (for
    `detectors.scene_lines`, whose detector finds each drawn stroke's two sides); with
    `distortion_k1`, each edge drawn as the curve a distorting lens makes of it
    (`lens_distortion.distort`)."""
    import cv2

    w, h = segments.image_size
    img = np.full((h, w, 3), background, np.uint8)
    if distortion_k1 == 0.0:
        for (x1, y1), (x2, y2) in segments.endpoints:
            cv2.line(img, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), (230, 230, 230),
                     thickness, cv2.LINE_AA)
        return img
    t = np.linspace(0.0, 1.0, 48)[None, :, None]
    a, b = segments.endpoints[:, :1], segments.endpoints[:, 1:]
    curves = distort(a + t * (b - a), segments.image_size, distortion_k1)  # (N, 48, 2)
    cv2.polylines(img, list(np.round(curves).astype(np.int32)), False, (230, 230, 230), thickness, cv2.LINE_AA)
    return img


def write_scene_video(image: np.ndarray, path, frames: int = 24, fps: float = 30.0) -> None:
    """`frames` copies of a BGR `image` (`draw_scene`) as an MJPG video at `path`: a still
    camera's clip for the detector's whole path (`detectors.scene_lines.find_line_segments`)."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (image.shape[1], image.shape[0]))
    for _ in range(frames):
        writer.write(image)
    writer.release()
