"""The `--preview` video: per frame, the input image with the tracked 2D keypoints, beside the
reconstructed 3D skeleton seen from the video's camera and from the side (depth becomes left
and right there), with the floor grid and the foot contacts.

Streaming: the input video is decoded a second time frame by frame (`detectors.video.
iter_frames`) while the composite frames are encoded, so memory stays at a few frames whatever
the clip's length. The input panel is scaled to PREVIEW_HEIGHT pixels high.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from model.keypoints import Keypoints2D
from model import skeleton as S

from .camera_view import ViewCamera, camera_from_alignment, fit_distance, orbit_camera, yaw_of_camera
from .draw import PALETTE, Palette, canvas, draw_keypoints, draw_label, draw_legend, joint_colours, joint_side
from .scene import (ORBIT_FOCAL_PER_HEIGHT, GridSpec, SkeletonClip, clip_from_motion, framing, grid_for, render_view,
                    style_for)
from .writers import video_writer

PREVIEW_HEIGHT = 480
SIDE_ELEVATION_DEG = 10.0


def _even(n: float) -> int:
    """Nearest even integer >= 2 (video encoders want even frame sizes)."""
    return max(2, int(round(n / 2.0)) * 2)


@dataclass(frozen=True)
class PreviewStats:
    """What rendering the preview cost, seconds in total over `frames`.

    render_s: drawing and scaling the panels; encode_s: the MP4 encoder; decode_s: waiting for
    the next input frame (0 without a video). size: (width, height) of the composite frames.
    """

    frames: int
    render_s: float
    encode_s: float
    decode_s: float
    size: tuple[int, int]

    def ms_per_frame(self, seconds: float) -> float:
        return 1000.0 * seconds / self.frames if self.frames else 0.0

    def summary(self) -> str:
        return (f"preview: {self.frames} frames {self.size[0]}x{self.size[1]}, "
                f"render {self.ms_per_frame(self.render_s):.1f} ms/frame, "
                f"encode {self.ms_per_frame(self.encode_s):.1f} ms/frame, "
                f"decode {self.ms_per_frame(self.decode_s):.1f} ms/frame")


# One colour per person when several are drawn (BGR): distinct from each other, from the
# yellow of the contact rings and from the grey background; person 1 keeps the usual
# left-blue / right-red joints, so a one-person preview looks as it always did.
PERSON_COLOURS: tuple[tuple[int, int, int], ...] = (
    (80, 200, 80),  # green
    (220, 80, 220),  # magenta
    (230, 170, 60),  # sky blue
    (60, 140, 255),  # orange
    (200, 200, 90),  # teal
    (160, 100, 240),  # pink
)


def person_colours(person: int, names: Sequence[str]) -> np.ndarray:
    """Joint colours `(J, 3)` BGR of person `person` (0-based) of several: one solid colour per
    person, the left side drawn a little lighter and the right a little darker so the sides
    still read."""
    base = np.array(PERSON_COLOURS[person % len(PERSON_COLOURS)], dtype=np.float64)
    side = np.array([joint_side(n) for n in names])
    out = np.tile(base, (len(names), 1))
    out[side > 0] = base + 0.35 * (255.0 - base)
    out[side < 0] = 0.7 * base
    return out.round().astype(np.uint8)


class PreviewRenderer:
    """Composes the three preview panels for each frame of a clip.

    clip: the reconstructed motion (17 joints, world frame: Y up, floor at y = 0 when
        `floor` is on), or a sequence of them for people filmed together (`--person all`: one
        shared world frame), each drawn in its own colour (`PERSON_COLOURS`) and labelled.
    keypoints: the 2D keypoints the motion came from (same frames), one per clip.
    camera: the video's camera in that world frame, at the keypoints' full image size.
    floor: draw the ground grid (off for --camera-space, which has no floor).
    floor_heights: `(T,)` metres, the height of the floor under the first person per frame
        (`--person all`: someone on a box; a floor at another level, `postprocess.floor_levels`),
        where the grid is drawn; None: Y = 0 throughout.
    """

    def __init__(self, clip: SkeletonClip | Sequence[SkeletonClip], keypoints: Keypoints2D | Sequence[Keypoints2D],
                 camera: ViewCamera, floor: bool = True, height: int = PREVIEW_HEIGHT, palette: Palette = PALETTE,
                 floor_heights: np.ndarray | None = None):
        self.clips = (clip,) if isinstance(clip, SkeletonClip) else tuple(clip)
        self.keypoint_sets = (keypoints,) if isinstance(keypoints, Keypoints2D) else tuple(keypoints)
        if not self.clips or len(self.clips) != len(self.keypoint_sets):
            raise ValueError(f"{len(self.clips)} clips but {len(self.keypoint_sets)} keypoint sets")
        self.clip, self.keypoints = self.clips[0], self.keypoint_sets[0]
        self.palette = palette
        w, h = self.keypoints.image_size
        self.input_size = (_even(w * height / h), _even(height))
        self.height = self.input_size[1]
        # Keypoint pixels -> panel pixels (per axis: the even rounding may change the aspect a hair).
        self.kp_scale = np.array([self.input_size[0] / w, self.input_size[1] / h])
        self.camera = ViewCamera(camera.rotation, camera.position, camera.focal_px * self.input_size[1] / h,
                                 self.input_size, camera.lens_k1)
        self.side_size = (self.height, self.height)
        # Framed as one clip whose joints are everyone's: the side camera follows the group.
        fr = framing(self.clip if len(self.clips) == 1 else dataclasses.replace(
            self.clip, positions=np.concatenate([c.positions for c in self.clips], axis=1),
            parents=tuple(p + k * len(c.parents) if p >= 0 else -1 for k, c in enumerate(self.clips) for p in c.parents),
            joint_names=tuple(n for c in self.clips for n in c.joint_names), contacts=None, contact_joints=()))
        # The pipeline's world alignment puts the floor at y = 0 by definition: no guessing.
        self.framing = dataclasses.replace(fr, floor_y=0.0) if floor else fr
        self.floor = floor
        if len(self.clips) == 1:
            self.colour_sets = (joint_colours(self.clip.joint_names, palette),)
            self.kp_colour_sets = (joint_colours(S.JOINT_NAMES, palette),)
        else:
            self.colour_sets = tuple(person_colours(k, c.joint_names) for k, c in enumerate(self.clips))
            self.kp_colour_sets = tuple(person_colours(k, S.JOINT_NAMES) for k in range(len(self.clips)))
        self.colours, self.kp_colours = self.colour_sets[0], self.kp_colour_sets[0]
        self.side_yaw = yaw_of_camera(camera) + 90.0
        self.side_focal = ORBIT_FOCAL_PER_HEIGHT * self.height
        self.side_distance = fit_distance(max(self.framing.person_extent_m, 2.0), self.side_focal, self.height, 0.85)
        self.camera_grid = grid_for(self.framing) if floor else None
        self.floor_heights = None if floor_heights is None or not floor else np.asarray(floor_heights, dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of a composite frame."""
        return (2 * self.input_size[0] + self.side_size[0], self.height)

    @property
    def num_frames(self) -> int:
        return self.clip.num_frames

    def side_camera(self, t: int) -> ViewCamera:
        """Looks across the video camera's line of sight, following the performer smoothly."""
        target = self.framing.track[t].copy()
        return orbit_camera(target, self.side_yaw, SIDE_ELEVATION_DEG, self.side_distance, self.side_focal,
                            self.side_size)

    def input_panel(self, t: int, frame: np.ndarray | None) -> np.ndarray:
        if frame is None:
            img = canvas(self.input_size, self.palette)
        else:
            img = cv2.resize(frame, self.input_size, interpolation=cv2.INTER_LINEAR)  # INTER_AREA: 10x slower
        thickness, radius = style_for(self.input_size)
        several = len(self.clips) > 1
        for k, (kp, colours) in enumerate(zip(self.keypoint_sets, self.kp_colour_sets)):
            if t >= kp.num_frames:
                continue
            pts = np.array(kp.points[t], dtype=np.float64)
            pts[:, :2] *= self.kp_scale
            draw_keypoints(img, pts, S.PARENTS, colours, thickness=thickness, radius=radius)
            seen = pts[:, 2] > 0
            if several and seen.any():  # "1", "2", ... above each person's head
                x, y = pts[seen, 0].mean(), pts[seen, 1].min() - 4 * radius
                draw_label(img, str(k + 1), (int(x), int(max(y, 12))), palette=self.palette)
        draw_label(img, f"input + 2D keypoints   #{t}  {t / self.clip.fps:.2f} s", palette=self.palette)
        if several:
            draw_label(img, f"{len(self.clips)} people, one colour each", (8, 44), palette=self.palette)
        else:
            draw_legend(img, self.palette)
        return img

    def _view(self, t: int, camera: ViewCamera, grid, label: str) -> np.ndarray:
        """Everyone through `camera` onto one canvas (the grid under the first person)."""
        if len(self.clips) == 1:
            return render_view(self.clip, t, camera, grid, label=label, colours=self.colours, palette=self.palette)
        img = None
        for k, (clip, colours) in enumerate(zip(self.clips, self.colour_sets)):
            img = render_view(clip, min(t, clip.num_frames - 1), camera, grid if k == 0 else None,
                              colours=colours, palette=self.palette, image=img)
        return draw_label(img, label, palette=self.palette)

    def grids(self, t: int) -> tuple[GridSpec | None, GridSpec | None]:
        """The floor grids of frame `t` for the camera view (under the whole clip) and the side
        view (around the performer), at the floor the first person stands on then; None, None
        without a floor."""
        if not self.floor:
            return None, None
        camera_grid, side_grid = self.camera_grid, grid_for(self.framing, t, follow=True)
        if self.floor_heights is not None:
            y = float(self.floor_heights[min(t, len(self.floor_heights) - 1)])
            camera_grid, side_grid = dataclasses.replace(camera_grid, y=y), dataclasses.replace(side_grid, y=y)
        return camera_grid, side_grid

    def render(self, t: int, frame: np.ndarray | None = None) -> np.ndarray:
        """The composite `(height, width, 3)` BGR frame for frame `t` and its input image."""
        left = self.input_panel(t, frame)
        camera_grid, side_grid = self.grids(t)
        middle = self._view(t, self.camera, camera_grid, "3D, camera view")
        right = self._view(t, self.side_camera(t), side_grid, "3D, side view")
        return np.concatenate([left, middle, right], axis=1)


def write_preview(
    path: str | Path,
    renderer: PreviewRenderer,
    frames: Iterable[np.ndarray] | None,
    fps: float,
    progress: Callable[[int, int], None] | None = None,
) -> PreviewStats:
    """Render every frame of `renderer`'s clip to an MP4 at `path` (atomically), pulling the
    matching input image from `frames` one at a time (None: blank input panels; a video that
    ends early gives blank panels for the rest). `progress(done, total)` after each frame."""
    T = renderer.num_frames
    it = iter(frames) if frames is not None else None
    render_s = encode_s = decode_s = 0.0
    try:
        with video_writer(path, fps, renderer.size) as write:
            for t in range(T):
                t0 = time.perf_counter()
                frame = next(it, None) if it is not None else None
                t1 = time.perf_counter() if it is not None else t0
                composite = renderer.render(t, frame)
                t2 = time.perf_counter()
                write(composite)
                t3 = time.perf_counter()
                decode_s += t1 - t0
                render_s += t2 - t1
                encode_s += t3 - t2
                if progress is not None:
                    progress(t + 1, T)
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()  # stops the decoder thread of detectors.video.iter_frames
    return PreviewStats(frames=T, render_s=render_s, encode_s=encode_s, decode_s=decode_s, size=renderer.size)


def render_pipeline_preview(
    path: str | Path,
    motion,
    keypoints: Keypoints2D | Sequence[Keypoints2D],
    alignment,
    focal_px: float,
    world_aligned: bool,
    video: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    lens_k1: float = 0.0,
    floor_heights: np.ndarray | None = None,
) -> PreviewStats:
    """The pipeline's preview: `motion` (a `model.motion.Motion` after post-processing, or one
    per person for `--person all`, all in one world frame), the `keypoints` it came from (one
    per motion), the `alignment` (`model.postprocess.world.WorldAlignment`, shared by the
    people) and focal length that relate it to the video's camera, and the input `video` (None
    for OpenPose input: keypoints on a blank canvas of the image size). `lens_k1`: the lens
    distortion the scene's edges showed (`MotionReport.lens_k1`), which the motion was read
    without: the joints are drawn through it, onto the video's bent image. `floor_heights`:
    see `PreviewRenderer`."""
    several = isinstance(motion, (list, tuple))
    clips = [clip_from_motion(m) for m in motion] if several else clip_from_motion(motion)
    first = keypoints[0] if several else keypoints
    if alignment is None:  # camera space: world = camera frame
        camera = camera_from_alignment(np.eye(3), np.zeros(3), focal_px, first.image_size, lens_k1)
    else:
        camera = camera_from_alignment(alignment.matrix(), alignment.translation, focal_px, first.image_size, lens_k1)
    renderer = PreviewRenderer(clips, keypoints, camera, floor=world_aligned, floor_heights=floor_heights)
    frames = None
    if video is not None:
        from detectors.video import iter_frames

        frames = iter_frames(video)
    return write_preview(path, renderer, frames, (motion[0] if several else motion).fps, progress)
