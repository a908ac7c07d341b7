"""Video input: probe a file (`open_video`) and stream its frames upright (`iter_frames`).

Decoding runs on a reader thread that fills a small bounded queue, so decoding the next frames
overlaps the detector's work on the current one (OpenCV's decoder releases the GIL). Frames are
BGR `uint8` arrays `(height, width, 3)`, the layout every cv2 / MediaPipe call here expects.

Rotation: phone videos store landscape frames plus a display-rotation tag. OpenCV's FFmpeg
backend rotates frames itself when `CAP_PROP_ORIENTATION_AUTO` is on (its default); where a
backend reports the tag but does not apply it, we rotate here. Either way frames come out
upright and `VideoInfo.width/height` are the upright size (taken from a decoded frame, not the
container header).
"""

from __future__ import annotations

import itertools
import os
import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# FFmpeg logs straight to stderr ("moov atom not found" for a cut file), which would put a
# second line beside the CLI's one-line error. Quiet unless the user asks (read when OpenCV's
# FFmpeg backend first opens a file, so it must be set before any capture).
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2
import numpy as np

from model.errors import InputError

# Fallback when the container reports no usable frame rate (some streams report 0 or NaN).
DEFAULT_FPS = 30.0
_QUEUE_FRAMES = 8  # ~8 x 5 MB for a 1080p stream; enough to hide decode jitter


@dataclass(frozen=True)
class VideoInfo:
    """What the pipeline needs to know about a video.

    fps: frames per second (DEFAULT_FPS when the file reports none).
    frame_count: frames the container announces (an estimate for some formats;
        `iter_frames` yields what actually decodes).
    width, height: pixels of the upright frames that `iter_frames` yields.
    rotation_degrees: display rotation stored in the file (0, 90, 180 or 270, clockwise),
        already applied to the yielded frames.
    """

    path: Path
    fps: float
    frame_count: int
    width: int
    height: int
    rotation_degrees: int = 0


_ROTATE = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


@dataclass(frozen=True)
class _Opened:
    capture: cv2.VideoCapture
    rotation_degrees: int
    rotate_here: bool  # the backend reports a rotation it does not apply


def _open(path: Path) -> _Opened:
    """Open `path` with cv2, or raise InputError naming it."""
    if not path.exists():
        raise InputError("video file not found", path)
    if not path.is_file():
        raise InputError("not a file (expected a video file)", path)
    if path.stat().st_size == 0:
        raise InputError("video file is empty (0 bytes)", path)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise InputError("not a video file, or a format OpenCV cannot decode", path)
    meta = cap.get(cv2.CAP_PROP_ORIENTATION_META)
    rotation = round(meta) % 360 if np.isfinite(meta) else 0
    if rotation not in _ROTATE:
        rotation = 0
    auto = cap.get(cv2.CAP_PROP_ORIENTATION_AUTO)
    return _Opened(cap, rotation, rotate_here=bool(rotation) and auto != 1)


def _upright(frame: np.ndarray, opened: _Opened) -> np.ndarray:
    if opened.rotate_here:
        return cv2.rotate(frame, _ROTATE[opened.rotation_degrees])
    return frame


def open_video(path: str | Path) -> VideoInfo:
    """Probe `path`: frame rate, frame count, upright size, rotation.

    Decodes the first frame to prove the file is readable. Raises InputError naming the file
    when it is missing, empty, not a video or undecodable, or has no frames.
    """
    path = Path(path)
    opened = _open(path)
    cap = opened.capture
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise InputError("video has no decodable frames", path)
        frame = _upright(frame, opened)
        fps = cap.get(cv2.CAP_PROP_FPS)
        fps = float(fps) if np.isfinite(fps) and 0 < fps < 1000 else DEFAULT_FPS
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        count = int(count) if np.isfinite(count) and count > 0 else 1
        return VideoInfo(path=path, fps=fps, frame_count=count, width=int(frame.shape[1]),
                         height=int(frame.shape[0]), rotation_degrees=opened.rotation_degrees)
    finally:
        cap.release()


def read_frames_at(path: str | Path, indices) -> Iterator[tuple[int, np.ndarray]]:
    """Yield `(index, frame)` for the upright BGR frames at `indices` (ascending), by seeking:
    for reading a few frames of a long clip without decoding all of it. A frame the decoder
    cannot reach is skipped. InputError, as for `open_video`, when the file cannot be opened."""
    path = Path(path)
    opened = _open(path)
    cap = opened.capture
    try:
        for index in sorted({int(i) for i in indices}):
            if not cap.set(cv2.CAP_PROP_POS_FRAMES, index):
                continue
            ok, frame = cap.read()
            if ok and frame is not None:
                yield index, _upright(frame, opened)
    finally:
        cap.release()


class _End:
    """Queue sentinel: the reader finished (cleanly, or with `error`)."""

    def __init__(self, error: BaseException | None = None):
        self.error = error


def _reader(opened: _Opened, out: queue.Queue, stop: threading.Event, every: int = 1) -> None:
    """Thread body: decode every `every`-th frame into `out` until the stream ends or `stop` is
    set (the others are only grabbed: decoded, not converted to BGR)."""
    end = _End()
    try:
        for i in itertools.count():
            if stop.is_set():
                break
            if i % every:
                if not opened.capture.grab():
                    break
                continue
            ok, frame = opened.capture.read()
            if not ok or frame is None:
                break
            frame = _upright(frame, opened)
            while not stop.is_set():
                try:
                    out.put(frame, timeout=0.1)
                    break
                except queue.Full:
                    continue
    except BaseException as exc:  # noqa: BLE001  handed to the consumer, which re-raises it
        end = _End(exc)
    finally:
        opened.capture.release()
    while not stop.is_set():
        try:
            out.put(end, timeout=0.1)
            return
        except queue.Full:
            continue


def iter_frames(path: str | Path, queue_frames: int = _QUEUE_FRAMES, every: int = 1) -> Iterator[np.ndarray]:
    """Yield the upright BGR frames `(height, width, 3) uint8` of `path` (every `every`-th:
    0, k, 2k, ...), decoded ahead on a reader thread holding at most `queue_frames` frames.

    The file is opened (and InputError raised, like `open_video`) at the call, not at the first
    `next()`. Closing the generator early (break, exception, garbage collection) stops and joins
    the thread. A decoder error is re-raised as InputError naming the file, as is a stream that
    yields no frame at all.
    """
    path = Path(path)
    return _frames(path, _open(path), max(1, queue_frames), max(1, int(every)))


class VideoFrames:
    """The upright BGR frames `(height, width, 3) uint8` of a video (every `k`-th: 0, k, 2k,
    ...), decoded afresh by `iter_frames` each time they are iterated, so that a detector can
    read the clip twice (choose whom to follow, then follow them) with memory staying at a few
    frames. `every(m)` gives every m-th of these."""

    def __init__(self, path: str | Path, k: int = 1):
        self.path = Path(path)
        self.k = max(1, int(k))

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter_frames(self.path, every=self.k)

    def every(self, m: int) -> VideoFrames:
        return VideoFrames(self.path, self.k * max(1, int(m)))


def _frames(path: Path, opened: _Opened, queue_frames: int, every: int = 1) -> Iterator[np.ndarray]:
    frames: queue.Queue = queue.Queue(maxsize=queue_frames)
    stop = threading.Event()
    thread = threading.Thread(target=_reader, args=(opened, frames, stop, every),
                              name=f"video-reader:{path.name}", daemon=True)
    thread.start()
    count = 0
    try:
        while True:
            item = frames.get()
            if isinstance(item, _End):
                if item.error is not None:
                    if isinstance(item.error, InputError):
                        raise item.error
                    raise InputError(f"video decoding failed after {count} frames: {item.error}",
                                     path) from item.error
                break
            count += 1
            yield item
        if count == 0:
            raise InputError("video has no decodable frames", path)
    finally:
        stop.set()
        thread.join()
