"""Find the people in a clip cheaply, and choose whom to follow, before following anyone.

The choose pass runs the tiled multi-person source (`blazepose.TasksPoseSource`: every tile
searched and tracked, so small people in wide frames are found) on every CHOOSE_EVERY-th frame
only, links the people it finds into tracks (`detectors.tracking`, its limits rescaled to the
stride) and ranks them as before: the largest sum of box heights over the clip first. The boxes
of the chosen tracks become the guides (`person_follow.Guide`) of the follow pass, which runs
one landmark tracker per chosen person on every frame (`detectors.person_follow`).

The rank is the same quantity as when every frame was detected (pixel-frames), sampled: on the
Sports2D demo the man on the box, then the walking woman (tests/test_detectors_person_choice.py
compares the two paths). Costs: the choose pass decodes the whole clip (the skipped frames are
only grabbed, not converted) and runs the tiles on a sixth of the frames.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator

import cv2
import numpy as np

from detectors import tracking as tr
from detectors.person_follow import Guide

# Frames between two choose-pass detections: 5 a second at 30 fps. People who are in view for
# less than a few of these are not chosen anyway (they rank low).
CHOOSE_EVERY = 6
# A clip is searched on at least this many frames (short clips more densely than CHOOSE_EVERY).
MIN_SEARCHED = 10


def choose_stride(num_frames: int, every: int = CHOOSE_EVERY) -> int:
    """Frames between choose-pass detections for a clip of `num_frames`: `every`, or fewer for
    clips under `every` x MIN_SEARCHED frames (2 frames: both searched)."""
    return max(1, min(int(every), int(num_frames) // MIN_SEARCHED))


# The linker's centre gate (box heights between two detections) grows with the stride, but no
# further than this: at 6 x 0.5 a track whose person was lost mid-flip took the walking woman,
# alone in the frame then, 3 heights away (Sports2D frame 174). Stitching still joins the
# fragments of fast motion.
MAX_CENTRE_DIST = 1.0
# Share of the detection time the choose pass takes, for the progress bar's ETA: 26 % of the
# CPU time and 27 % of the wall time on the Sports2D demo and on its man alone played back and
# forth to 460 frames (Intel Xeon, shared machine).
CHOOSE_SHARE = 0.25


def timestamps(fps: float) -> Iterator[int]:
    """Strictly increasing frame timestamps in ms (MediaPipe's VIDEO mode requires it)."""
    last, i = -1, 0
    while True:
        ms = max(last + 1, round(i * 1000.0 / fps))
        yield ms
        last, i = ms, i + 1


def find_people(frames: Iterable[np.ndarray], fps: float, source, params: tr.TrackingParams,
                progress: Callable[[int], None] | None = None) -> tuple[list[tr.Track], int]:
    """Tracks of everyone `source` finds in `frames` (BGR `(H, W, 3)` uint8, the choose pass's
    sample of the clip at `fps`), best first (`tracking.rank_tracks`), and the frames read.
    Track frames count the sampled frames; `params` must be scaled to the sample
    (`tracking.params_for_stride`). `progress(n)` after each sampled frame."""
    boxes: list[np.ndarray] = []
    scores: list[np.ndarray] = []
    rgb = ((cv2.cvtColor(f, cv2.COLOR_BGR2RGB), ms) for f, ms in zip(frames, timestamps(fps)))
    for n, poses in enumerate(source.stream(rgb), start=1):
        boxes.append(tr.boxes_from_points(poses) if len(poses) else np.zeros((0, 4)))
        scores.append(poses[..., 2].mean(axis=1) if len(poses) else np.zeros(0))
        if progress is not None:
            progress(n)
    return tr.rank_tracks(tr.link_tracks(boxes, scores, params)), len(boxes)


def choose_params(params: tr.TrackingParams, stride: int) -> tr.TrackingParams:
    """The linker's limits for detections every `stride`-th frame (`tracking.params_for_stride`,
    the centre gate capped at MAX_CENTRE_DIST)."""
    scaled = tr.params_for_stride(params, stride)
    return dataclasses.replace(scaled, max_centre_dist=min(scaled.max_centre_dist,
                                                           max(MAX_CENTRE_DIST, params.max_centre_dist)))


def guide_of(track: tr.Track, stride: int) -> Guide:
    """The follow pass's guide for a choose-pass track whose frames are every `stride`-th."""
    return Guide(frames=np.asarray(track.frames, dtype=np.int64) * stride,
                 boxes=np.stack(track.boxes).astype(np.float64), reach=stride)
