"""The scene's straight edges in a few frames of a video, for `model.scene_lines` to read world
up from: OpenCV's line segment detector (LSD: von Gioi, Jakubowicz, Morel & Randall, IPOL 2012),
on a handful of frames spread over the clip, with the performer's own outline left out.

Why only a few frames: the edges that matter belong to a fixed scene, and each frame costs one
detector pass (0.1-0.3 s at 1280 px on the AMD EPYC of bench/RESULTS.md section 22); 8 frames
show whether the camera stays fixed. On the usual path the frames are kept as the pose detector
reads them (`FrameKeeper`); elsewhere they are sought in the file.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from model.keypoints import Keypoints2D
from model.scene_lines import LineSegments

FRAMES = 8
MAX_SIDE_PX = 1280  # frames are searched at most this large (LSD's cost grows with the area)
MIN_LENGTH = 0.025  # shortest edge kept, as a share of the image diagonal (~37 px at 1280x720)
PERSON_MARGIN = 0.15  # the performer's keypoint box grown by this share of its height on each side
MIN_CONFIDENCE = 0.2  # keypoints that count toward the performer's box


def frame_indices(frames_total: int, count: int = FRAMES) -> np.ndarray:
    """`count` frame indices spread evenly over a clip of `frames_total` frames (its first and
    last included), fewer when the clip is shorter."""
    if frames_total <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, frames_total - 1, min(count, frames_total))).astype(np.int64))


def person_boxes(kp: Keypoints2D, frame: int, margin: float = PERSON_MARGIN) -> np.ndarray:
    """`(P, 4)` boxes (x0, y0, x1, y1) in pixels around the performer in `frame` (their confident
    keypoints, grown by `margin` of the box height on each side, more above for the hair), or
    `(0, 4)` when they are not seen there."""
    pts = np.asarray(kp.points[frame], dtype=np.float64)
    seen = pts[:, 2] >= MIN_CONFIDENCE
    if seen.sum() < 2:
        return np.zeros((0, 4))
    x0, y0 = pts[seen, :2].min(axis=0)
    x1, y1 = pts[seen, :2].max(axis=0)
    pad = margin * max(y1 - y0, x1 - x0, 1.0)
    return np.array([[x0 - pad, y0 - 2 * pad, x1 + pad, y1 + pad]])


def _touches_box(ends: np.ndarray, boxes: np.ndarray, samples: int = 9) -> np.ndarray:
    """`(N,)` whether any of `samples` points along each edge `(N, 2, 2)` lies in any box."""
    if ends.shape[0] == 0 or boxes.shape[0] == 0:
        return np.zeros(ends.shape[0], dtype=bool)
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = ends[:, :1] + t * (ends[:, 1:] - ends[:, :1])  # (N, S, 2)
    hit = np.zeros(ends.shape[0], dtype=bool)
    for x0, y0, x1, y1 in boxes:
        inside = (pts[..., 0] >= x0) & (pts[..., 0] <= x1) & (pts[..., 1] >= y0) & (pts[..., 1] <= y1)
        hit |= inside.any(axis=1)
    return hit


def small_grey(frame_bgr: np.ndarray, max_side: int = MAX_SIDE_PX) -> tuple[np.ndarray, float]:
    """The frame in grey, at most `max_side` pixels large (uint8), and the scale it was shrunk by."""
    h, w = frame_bgr.shape[:2]
    grey = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY) if frame_bgr.ndim == 3 else frame_bgr
    scale = min(1.0, max_side / max(h, w))
    if scale < 1.0:
        grey = cv2.resize(grey, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    return grey, scale


def content_box(grey: np.ndarray, flat: float = 3.0) -> tuple[tuple[int, int], tuple[int, int]]:
    """((x0, y0), (x1, y1)): the frame without flat bars along its sides, rows or columns whose
    pixels vary by less than `flat` grey levels (standard deviation) from their edge inwards,
    plus 2 pixels so that the bar's own boundary is left out too."""
    g = grey.astype(np.float32)
    rows, cols = g.std(axis=1) >= flat, g.std(axis=0) >= flat

    def span(busy: np.ndarray) -> tuple[int, int]:
        idx = np.flatnonzero(busy)
        if idx.size == 0:
            return 0, busy.size
        lo, hi = int(idx[0]), int(idx[-1]) + 1
        return (lo + 2 if lo > 0 else 0), (hi - 2 if hi < busy.size else hi)

    (y0, y1), (x0, x1) = span(rows), span(cols)
    return (x0, y0), (x1, y1)


def segments_in_frame(grey: np.ndarray, scale: float, image_size: tuple[int, int], detector: cv2.LineSegmentDetector,
                      min_length: float = MIN_LENGTH) -> np.ndarray:
    """`(N, 2, 2)` pixel ends, at full size, of the straight edges in one frame given as
    `small_grey` returns it, at least `min_length` of the diagonal of `image_size` long. Flat
    bars along the frame's sides (letterboxing, pillarboxing) are cut off first: their inner
    edges are straight lines of the frame, not of the scene, and would read as a level camera."""
    (x0, y0), (x1, y1) = content_box(grey)
    found = detector.detect(np.ascontiguousarray(grey[y0:y1, x0:x1]))[0] if x1 - x0 > 8 and y1 - y0 > 8 else None
    if found is None:
        return np.zeros((0, 2, 2))
    ends = (found.reshape(-1, 2, 2).astype(np.float64) + [x0, y0]) / scale
    keep = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=-1) >= min_length * float(np.hypot(*image_size))
    return ends[keep]


class FrameKeeper(Iterator[np.ndarray]):
    """Frames passing on their way to the detector, with small grey copies (`small_grey`) kept
    of those at `indices`: the edges can then be read without decoding the video again (8
    seeks cost about as much as the edge search itself). Use it in place of the frame iterator
    it wraps; like it, it can be read only once (`detectors.stride.can_reread` sees that)."""

    def __init__(self, frames: Iterable[np.ndarray], indices: np.ndarray):
        self._frames = iter(frames)
        self._next_index = 0
        self.wanted = {int(i) for i in indices}
        self.kept: dict[int, tuple[np.ndarray, float]] = {}

    def __next__(self) -> np.ndarray:
        frame = next(self._frames)
        if self._next_index in self.wanted:
            self.kept[self._next_index] = small_grey(frame)
        self._next_index += 1
        return frame


def find_line_segments(video: Path, kp: Keypoints2D, frames: int = FRAMES, people: list[Keypoints2D] | None = None,
                       kept: dict[int, tuple[np.ndarray, float]] | None = None) -> LineSegments:
    """The straight edges of `frames` frames spread over `video`, in the upright frames' pixels,
    with every edge that crosses the performer of `kp` (and each of `people`, when several were
    followed) left out: their limbs are straight too, and lean as they please. `kept`: the
    frames a `FrameKeeper` kept during detection, used instead of seeking when there are any."""
    if not kept:
        from .video import read_frames_at  # looked up at the call, as the pipeline imports detectors.video

        kept = {i: small_grey(f) for i, f in read_frames_at(video, frame_indices(kp.num_frames, frames))}
    detector = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD)
    size = tuple(kp.image_size)
    everyone = [kp] + list(people or [])
    ends, owner = [], []
    for index in sorted(kept):
        grey, scale = kept[index]
        found = segments_in_frame(grey, scale, size, detector)
        boxes = np.concatenate([person_boxes(p, index) for p in everyone if index < p.num_frames] or [np.zeros((0, 4))])
        found = found[~_touches_box(found, boxes)]
        ends.append(found)
        owner.append(np.full(found.shape[0], index, dtype=np.int64))
    if not ends:
        return LineSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64), size, 0)
    return LineSegments(np.concatenate(ends), np.concatenate(owner), size, len(kept))
