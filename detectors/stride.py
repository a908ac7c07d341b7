"""Detect on every k-th frame only, and fill the frames between by interpolation.

2D detection is nearly all of `motionet video`'s time (bench/RESULTS.md), and the network runs
at 30 frames/s (model.library.MODEL_FPS) whatever the video's rate. Running the detector at a
lower rate (`--detect-fps`) divides its cost by the stride k; the skipped frames get keypoints
linearly interpolated between the detections either side, so every input frame still has
keypoints and the output keeps one frame per input frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace

import numpy as np

from model.keypoints import Keypoints2D


def detection_stride(video_fps: float, detect_fps: float | None) -> int:
    """Frames per detection: the smallest k with video_fps / k <= detect_fps, allowing 2 % so
    that 29.97 or 30.5 fps video counts as 30 (1 = every frame)."""
    if detect_fps is None or not video_fps > 0:
        return 1
    if not detect_fps > 0:
        raise ValueError(f"detection rate must be positive, got {detect_fps}")
    return max(1, math.ceil(0.98 * video_fps / detect_fps))


class EveryKth:
    """Iterate over every k-th item of `frames` (0, k, 2k, ...) and count all of them in `total`.
    Iterating again starts over when `frames` does (see `can_reread`)."""

    def __init__(self, frames: Iterable, k: int):
        if k < 1:
            raise ValueError(f"stride must be at least 1, got {k}")
        self._frames = frames
        self.k = k
        self.total = 0

    def __iter__(self) -> Iterator:
        for i, frame in enumerate(self._frames):
            self.total = i + 1
            if i % self.k == 0:
                yield frame


def can_reread(frames: Iterable) -> bool:
    """Whether iterating `frames` again starts from the first frame again (a list,
    `detectors.video.VideoFrames`, an EveryKth of one), rather than going on where a used-up
    iterator stopped."""
    if isinstance(frames, EveryKth):
        return can_reread(frames._frames)
    return not isinstance(frames, Iterator)


def every_kth(frames: Iterable, k: int) -> Iterable:
    """Every k-th of `frames` (0, k, 2k, ...): `frames.every(k)` where it has one (a video
    decoder then skips converting the others), else an EveryKth."""
    if isinstance(frames, EveryKth):
        return every_kth(frames._frames, frames.k * k)
    every = getattr(frames, "every", None)
    return every(k) if callable(every) else EveryKth(frames, k)


def interpolate_keypoints(detected: np.ndarray, k: int, total: int) -> np.ndarray:
    """Keypoints `(n, J, 3)` (x, y, confidence) detected on frames 0, k, 2k, ... -> `(total, J, 3)`.

    A joint between two detections is interpolated linearly in x, y and confidence when both
    detections have it (confidence > 0), and is missing (all 0) otherwise. Frames after the
    last detection (fewer than k) hold its values.
    """
    n = detected.shape[0]
    if n == 0:
        return np.zeros((total,) + detected.shape[1:])
    if total > n * k or total <= (n - 1) * k:
        raise ValueError(f"{n} detections every {k} frames cannot cover {total} frames")
    t = np.arange(total)
    i0 = np.minimum(t // k, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = ((t - i0 * k) / k)[:, None, None]
    w = np.where((i1 == i0)[:, None, None], 0.0, w)  # hold after the last detection
    a, b = detected[i0], detected[i1]
    out = (1.0 - w) * a + w * b
    present = (a[..., 2] > 0) & ((b[..., 2] > 0) | (w[..., 0] == 0.0))
    return np.where(present[..., None], out, 0.0)


def detect_strided(detector, frames: Iterable[np.ndarray], info, stride: int,
                   progress: Callable[[int], None] | None = None, every_person: bool = False):
    """`detector.detect` on every `stride`-th of `frames`, interpolated back to every frame
    (`every_person`: `detector.detect_all`, a list of Keypoints2D, best first).

    The detector's tracking limits (`params`, if it has them) are rescaled to the stride
    (`tracking.params_for_stride`), and its `last_choice` (`last_choices`) counts are restated
    in video frames; `progress(n)` gets the work done so far in video frames. `detector` must
    be this video's own (it is changed). `info` is the video's VideoInfo; the detector sees
    fps / stride.
    """
    every = EveryKth(frames, stride)
    if stride > 1 and hasattr(detector, "params"):  # tracking limits are per detection step
        from detectors.tracking import params_for_stride

        detector.params = params_for_stride(detector.params, stride)
    # progress: n of the detector's frames (each one `stride` video frames; a detector that reads
    # the frames twice counts both readings in the same n)
    detect = detector.detect_all if every_person else detector.detect
    kps = detect(every, replace(info, fps=info.fps / stride), None if progress is None else lambda n: progress(n * stride))
    kps = list(kps) if every_person else [kps]
    if stride > 1:
        kps = [Keypoints2D(points=interpolate_keypoints(kp.points, stride, every.total), fps=info.fps,
                           image_size=kp.image_size,
                           source=f"{kp.source} (detected on every {_ordinal(stride)} frame, rest interpolated)")
               for kp in kps]
        choices = getattr(detector, "last_choices", None) or [getattr(detector, "last_choice", None)]
        restated = [_in_video_frames(choice, kp) for choice, kp in zip(choices, kps)]
        if hasattr(detector, "last_choice"):
            detector.last_choice = restated[0]
        if hasattr(detector, "last_choices"):
            detector.last_choices = restated
    return kps if every_person else kps[0]


def _in_video_frames(choice, kp: Keypoints2D):
    """A detector's PersonChoice (counts in detections) restated in the video frames of `kp`."""
    if not hasattr(choice, "first_frame"):
        return choice
    found = np.flatnonzero(np.any(kp.confidence > 0, axis=1))
    return replace(choice, num_frames=kp.num_frames, frames_found=len(found),
                   first_frame=int(found[0]) if len(found) else 0, last_frame=int(found[-1]) if len(found) else 0)


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"
