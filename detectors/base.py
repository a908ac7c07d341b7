"""The `Detector` interface of the video 2D stage and the factory the CLI calls.

A detector turns a clip's frames into one person's `Keypoints2D`. Heavy libraries (mediapipe,
onnxruntime) are imported only when a detector is made, so `import detectors` stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from model.keypoints import Keypoints2D
from detectors.video import VideoInfo
from model.errors import InputError

DETECTORS: tuple[str, ...] = ("blazepose", "onnx")
DEFAULT_DETECTOR = "blazepose"


@runtime_checkable
class Detector(Protocol):
    """Frames in, one person's 17-joint keypoints out.

    detect(frames, info, progress): frames are upright BGR uint8 `(H, W, 3)` in order (as
    `detectors.video.iter_frames` yields them; consumed once); `progress(n)` is called after
    each frame with the number of frames done so far. Returns `(T, 17, 3)` px + confidence for
    the T frames read, confidence 0 where the person or a joint was not found.
    """

    name: str

    def detect(self, frames: Iterable[np.ndarray], info: VideoInfo,
               progress: Callable[[int], None] | None = None) -> Keypoints2D: ...


def make_detector(name: str = DEFAULT_DETECTOR, model_path: Path | None = None,
                  person: int | None = None, max_people: int | None = None,
                  parallel_frames: int | None = None, choose_every: int | None = None) -> Detector:
    """The detector called `name` ("blazepose", the default, or "onnx").

    model_path: the ONNX pose model, required for "onnx" (and only used by it).
    person: which person to follow, 1 = the largest and most persistent (the default), 2 the
        next, ... (see detectors.tracking).
    max_people: people BlazePose (which finds the people for both detectors) tracks at once per
        image tile; None = as many as `person` asks for, 1 by default (detectors.blazepose).
    parallel_frames: consecutive frames BlazePose works on at once, each tile's trackers taking
        turns; None = detectors.blazepose.PHASES (2), 1 = one tracker per tile.
    choose_every: frames between the choose pass's searches for people when BlazePose chooses,
        then follows (frames it can read twice); None = detectors.person_choice.CHOOSE_EVERY.
    Raises InputError for an unknown name, a missing or unusable model, or a bad person number.
    """
    if person is not None and int(person) < 1:
        raise InputError(f"person must be 1 or more (1 = the most prominent person), got {person}")
    if max_people is not None and int(max_people) < 1:
        raise InputError(f"max people must be 1 or more, got {max_people}")
    if parallel_frames is not None and int(parallel_frames) < 1:
        raise InputError(f"parallel frames must be 1 or more, got {parallel_frames}")
    if choose_every is not None and int(choose_every) < 1:
        raise InputError(f"choose every must be 1 or more frames, got {choose_every}")
    if name == "blazepose":
        if model_path is not None:
            raise InputError("a detector model is only used with the onnx detector", model_path)
        from detectors.blazepose import BlazePoseDetector

        return BlazePoseDetector(person=person, max_people=max_people, phases=parallel_frames,
                                 choose_every=choose_every)
    if name == "onnx":
        if choose_every is not None:
            raise InputError("choosing on every N-th frame is for the blazepose detector only")
        if model_path is None:
            raise InputError("the onnx detector needs a pose model file (FILE.onnx)")
        from detectors.onnx_pose import OnnxPoseDetector

        return OnnxPoseDetector(Path(model_path), person=person, max_people=max_people, phases=parallel_frames)
    raise InputError(f"unknown detector {name!r}; choose one of: {', '.join(DETECTORS)}")
