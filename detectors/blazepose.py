"""BlazePose (MediaPipe) 2D keypoints for one person chosen among several.

Everything runs offline from the files inside the mediapipe wheel:
`modules/pose_detection/pose_detection.tflite` (person detector) and
`modules/pose_landmark/pose_landmark_full.tflite` (the landmark model that the legacy
`mp.solutions.pose.Pose(model_complexity=1)` uses; complexities 0 and 2 download their model,
so they are not offered).

Multi-person: the legacy solution follows a single person, whoever it happens to find first,
and jumps to someone else when it loses them. The wheel has no `.task` bundle for the newer
`mediapipe.tasks` PoseLandmarker (which tracks up to `num_poses` people), but one can be built
from the two files above: the Tasks API only needs each model's input normalisation written
as TFLite metadata (detector: RGB scaled to [-1, 1]; landmarks: [0, 1], the ranges of the
legacy graphs), and a zip of the two named models. `_tasks_bundle` does that in memory, using
mediapipe's own metadata writer. On the Sports2D clip its landmarks match the legacy
solution's to typically 1-5 px mean per pose (the rest is the legacy temporal filter).
Should the bundle not build (another mediapipe release), we fall back to the legacy
single-person solution, which the same tracking then follows as far as it stays on one person.

Choose, then follow (`choose_then_follow`, what `BlazePoseDetector` does with frames it can
read twice): the clip is first searched on every 6th frame for everyone
(`detectors.person_choice`), then the chosen person, or everyone with `--person all`, is
followed on every frame by one landmarker each on a crop around them
(`detectors.person_follow`). The search is the way everything was done before, and still is
for frames that can be read only once (`follow_person`):
wide frames are cut into overlapping square tiles, one landmarker each (see TasksPoseSource):
the person detector works on a 224 x 224 copy of its input, too coarse for people a third of
a 16:9 frame high. All people found in each frame become candidate boxes;
`detectors.tracking` links them into tracks over the whole clip and picks one (largest x most
persistent by default). On sports2d_demo.mp4 (1768 x 994, 230 frames): person 1 is the man
on the box (jumping jacks, a flip, the landing), found in 218 frames (missing 169-175,
179-180 mid-flip and 227-229 behind the tree); `--person 2` tracks two people per tile and
finds 2 tracks, the second the walking woman, frames 42-200 but 43 (with one person per tile she is
lost while she shares the man's tile). The tiny far figure is never detected.

Speed (this 2-core machine, `bench/bench_detector.py`, ms/frame): one person in a wide frame
(two tiles) 29.6 by default, 44.4 with one tracker per tile on every frame, 75.1 with two
people per tile; the same person in the middle of the frame (across both tiles) 30.8 / 46.4 /
75.7; two people 41.5 / 46.2 / 76.1; one person in a square frame (one tile) 23.7 / 41.1 / 70.9.
See MAX_PEOPLE, PHASES, SEARCH_EVERY and `detectors.tile_schedule` for where the differences
come from. Downscaling
frames by 2 before inference gave no reliable gain (the models see 224 / 256 px inputs
anyway) and moved landmarks by 3.5 px median (p90 16 px), so frames are used at full size.

Confidence: BlazePose gives each landmark `visibility` (probability it is inside the image
and not occluded) and `presence` (probability it is inside the image). We use `visibility`:
it is what OpenPose-style confidences mean (an occluded limb scores low), `presence` stays
near 1 for occluded limbs, and the legacy solution does not fill `presence` at all.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import itertools
import os
import sys
import zipfile
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from detectors import layouts
from detectors import stride as ST
from detectors import person_choice as pc
from detectors import person_follow as pf
from detectors import tracking as tr
from model.keypoints import Keypoints2D
from detectors.tile_schedule import TileSchedule
from detectors.video import VideoInfo
from model.errors import InputError

NUM_LANDMARKS = 33
MIN_CONFIDENCE = 0.5  # detection / presence / tracking thresholds (MediaPipe's defaults)
# People tracked at once per tile. While a landmarker tracks fewer than this, it runs the person
# detector again on every frame, so 2 per tile with one person in each costs the detector plus a
# landmark run per tile and frame. On sports2d_demo.mp4 (230 frames, two people in two tiles,
# one tracker per tile), 1 per tile: 12.3 s against 20.3 s for 2 (1.65x), the same person followed (218 vs 219 frames)
# and smoother landmarks (median 2D acceleration 3.9 vs 5.9 px/frame^2, p95 44 vs 74), the
# landmark model following its own tracked ROI instead of a fresh detection each frame.
# The price: of two people inside one tile only the first found is followed (`--max-people 2`).
MAX_PEOPLE = 1


def people_per_tile(person: int | None, max_people: int | None) -> int:
    """People each tile's landmarker tracks: `max_people` when given, else as many as the
    `person` rank asked for (a second person must be tracked too to be ranked), at least MAX_PEOPLE."""
    return int(max_people) if max_people is not None else max(MAX_PEOPLE, int(person or 1))


# The Tasks bundle's member names and each model's input range (RGB 0-255 -> (v - mean) / std).
_DETECTOR_FILE = ("pose_detection", "pose_detection.tflite", "pose_detector.tflite", 127.5, 127.5)
_LANDMARK_FILE = ("pose_landmark", "pose_landmark_full.tflite", "pose_landmarks_detector.tflite", 0.0, 255.0)


@contextlib.contextmanager
def quiet_native_stderr(enabled: bool = True) -> Iterator[None]:
    """Send file descriptor 2 to /dev/null for the duration.

    MediaPipe's C++ side (absl, TFLite) prints INFO/WARNING lines straight to fd 2 before
    absl logging is initialised; no environment variable or Python logger reaches them
    (GLOG_minloglevel is ignored by this release). Used only around model creation and the
    inferences until a first pose (where they are printed), so a progress display on stderr
    is hidden at most while nobody has been found; Python exceptions propagate normally.
    """
    if not enabled:
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no real fd 2 (embedded, captured)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _mediapipe_modules() -> Path:
    import mediapipe

    return Path(mediapipe.__file__).resolve().parent / "modules"


@functools.lru_cache(maxsize=1)
def _tasks_bundle() -> bytes:
    """The PoseLandmarker `.task` bundle (a zip) built from the wheel's two models, in memory."""
    from mediapipe.tasks.python.metadata.metadata_writers import (
        metadata_writer,
        writer_utils,
    )

    members: dict[str, bytes] = {}
    for folder, filename, member, mean, std in (_DETECTOR_FILE, _LANDMARK_FILE):
        model = bytearray((_mediapipe_modules() / folder / filename).read_bytes())
        writer = metadata_writer.MetadataWriter.create(model).add_general_info(member)
        writer.add_image_input([mean], [std])
        for i in range(len(writer_utils.get_output_tensor_types(model))):
            writer.add_feature_output(name=f"output_{i}")
        members[member] = bytes(writer.populate()[0])
    buffer = io.BytesIO()
    # Stored, not deflated: MediaPipe memory-maps the members.
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as bundle:
        for member, data in members.items():
            bundle.writestr(member, data)
    return buffer.getvalue()


class PoseSource(Protocol):
    """BlazePose per frame: RGB frame `(H, W, 3)` uint8 + timestamp in ms (increasing) ->
    `(N, 33, 3)` landmarks: x, y px and visibility, one row per person found.
    `stream` does the same for a sequence of frames, in order (and may work on several at once)."""

    description: str

    def __call__(self, rgb: np.ndarray, timestamp_ms: int) -> np.ndarray: ...

    def stream(self, frames: Iterable[tuple[np.ndarray, int]]) -> Iterator[np.ndarray]: ...

    def close(self) -> None: ...


def _to_array(landmarks, width: int, height: int) -> np.ndarray:
    return np.array([[lm.x * width, lm.y * height, lm.visibility] for lm in landmarks],
                    dtype=np.float64).reshape(-1, 3)


# Landmarkers per tile, taking alternate frames, so that consecutive frames are worked on at
# once. One landmarker is one thread (TFLite runs it on one core): 38.7 -> 19.8 ms/frame on a
# Sports2D tile with the person in it, each phase tracking at half the frame rate, landmarks
# 1.9 px median (p90 7.2) from the one-landmarker run (bench/RESULTS.md).
PHASES = 2
# Tiles that are the best view of nobody are searched for people (the person detector on the
# whole tile) only on every SEARCH_EVERY-th frame: a search costs about as much as tracking a
# person (32 vs 40 ms/frame on one core). Someone entering such a tile is picked up at most
# SEARCH_EVERY - 1 frames late, with a hole of PHASES - 1 frames after that (those frames were
# handed out before the answer came back): on the Sports2D clip the walking woman is found from
# frame 42 instead of 39 with every 3rd frame, and one person in a wide frame is detected 1.09x
# faster (30.4 vs 33.2 ms/frame). Where someone was lost, tiles are searched on every frame for
# LOST_GRACE frames (before that rule, every 5th frame broke the Sports2D man's track at his
# flip); a tile holding only a copy of someone tracked elsewhere on every COPY_SEARCH_EVERY-th.
# See detectors.tile_schedule.
SEARCH_EVERY = 6
COPY_SEARCH_EVERY = 10
LOST_GRACE = 30


class TasksPoseSource:
    """People per frame from mediapipe.tasks PoseLandmarker in VIDEO mode (it re-detects on every
    frame while fewer than `max_people` are tracked, and tracks the others from their landmarks).

    The person detector sees its input shrunk to 224 x 224; on a wide frame a standing adult
    is then ~40 px tall and is often missed (on the Sports2D clip: the first 8 frames, a
    woman's first 20, most of a flip). Wide frames are therefore cut into overlapping square
    tiles (`tracking.tile_spans`), each with its own landmarkers (their own tracking and
    smoothing, so tiles stay fixed); poses of one person seen by two tiles are merged
    (`tracking.merge_tile_poses`). `max_people` is per tile.

    Work is spread over `phases` landmarkers per tile (frame i goes to phase i % phases), each
    with a thread of its own that takes its frames in order, so up to `phases` frames are in
    flight at once (MediaPipe releases the GIL while it infers). `detectors.tile_schedule` says
    which tiles run on which frame: a tile tracks while it is the best view of someone, and is
    otherwise searched on every `search_every`-th frame, or on every frame for `lost_grace`
    frames where someone was lost. Which landmarker sees which frame depends only on the frame
    numbers and on earlier results, never on timing, so runs repeat exactly.
    """

    description = "mediapipe tasks PoseLandmarker (full), multi-person"

    def __init__(self, max_people: int = MAX_PEOPLE, min_confidence: float = MIN_CONFIDENCE,
                 quiet: bool = True, tiles: bool = True, phases: int = PHASES, search_every: int = SEARCH_EVERY,
                 copy_search_every: int = COPY_SEARCH_EVERY, lost_grace: int = LOST_GRACE):
        import mediapipe as mp
        from mediapipe.tasks.python import BaseOptions, vision

        self._mp = mp
        self._options = vision.PoseLandmarkerOptions(
            base_options=BaseOptions(model_asset_buffer=_tasks_bundle()),
            running_mode=vision.RunningMode.VIDEO, num_poses=int(max_people),
            min_pose_detection_confidence=min_confidence,
            min_pose_presence_confidence=min_confidence, min_tracking_confidence=min_confidence)
        self._create = vision.PoseLandmarker.create_from_options
        self._quiet = quiet
        self._tiles = tiles
        self._phases = max(1, int(phases))
        self._max_people = int(max_people)
        self._search = (int(search_every), int(copy_search_every), int(lost_grace))
        self._spans: list[tuple[int, int]] = []
        self._size: tuple[int, int] | None = None
        self._landmarkers: list[list] = []  # [tile][phase]
        self._workers: list[list[ThreadPoolExecutor]] = []  # one thread per landmarker
        self._schedule: TileSchedule | None = None
        self._frames = 0  # frames submitted
        self._last_ms = -1  # timestamp of the latest frame submitted
        self._found_any = False
        with quiet_native_stderr(quiet):  # fail here, not mid-clip, if the bundle is unusable
            self._all = [self._create(self._options)]

    def _layout(self, width: int, height: int) -> None:
        """Tiles for this frame size (set on the first frame; a clip has one size)."""
        self._size = (width, height)
        self._spans = tr.tile_spans(width, height) if self._tiles else [(0, width)]
        with quiet_native_stderr(self._quiet):
            while len(self._all) < len(self._spans) * self._phases:
                self._all.append(self._create(self._options))
        self._landmarkers = [self._all[k * self._phases:(k + 1) * self._phases] for k in range(len(self._spans))]
        self._workers = [[ThreadPoolExecutor(max_workers=1) for _ in range(self._phases)] for _ in self._spans]
        self._schedule = TileSchedule(self._spans, width, self._phases, self._max_people, *self._search)

    def __call__(self, rgb: np.ndarray, timestamp_ms: int) -> np.ndarray:
        return next(self.stream([(rgb, timestamp_ms)]))

    def stream(self, frames: Iterable[tuple[np.ndarray, int]]) -> Iterator[np.ndarray]:
        """Poses per frame of `(RGB frame, timestamp ms)` pairs, in order, `phases` at a time.

        Until the first pose is found, frames go one at a time with native stderr silenced:
        MediaPipe prints its warnings at model creation and at the first pose of the process,
        and fd 2 is process-wide, so nothing may run in the background while it is restored
        for the caller's progress display."""
        pending: deque[tuple[int, dict[int, Future]]] = deque()
        for rgb, timestamp_ms in frames:
            h, w = rgb.shape[:2]
            if self._size is None:
                self._layout(w, h)
            elif self._size != (w, h):
                raise ValueError(f"frame {self._frames}: frame size changed from {self._size} to {(w, h)} mid-clip")
            if not self._found_any:
                with quiet_native_stderr(self._quiet):
                    poses = self._collect(*self._submit(rgb, timestamp_ms))
                yield poses
                continue
            while len(pending) >= self._phases:
                yield self._collect(*pending.popleft())
            pending.append(self._submit(rgb, timestamp_ms))
        while pending:
            yield self._collect(*pending.popleft())

    def _submit(self, rgb: np.ndarray, timestamp_ms: int) -> tuple[int, dict[int, Future]]:
        """Start frame `self._frames` on its phase's landmarker in each tile the schedule runs."""
        i, phase = self._frames, self._frames % self._phases
        self._frames += 1
        self._last_ms = int(timestamp_ms)
        jobs = {}
        for k in range(len(self._spans)):
            if self._schedule.runs(k, i):
                jobs[k] = self._workers[k][phase].submit(self._detect_tile, k, phase, rgb, timestamp_ms)
        return i, jobs

    def _collect(self, i: int, jobs: dict[int, Future]) -> np.ndarray:
        """Frame i's poses from its tiles, merged (waits for them)."""
        per_tile = {}
        for k, job in jobs.items():
            poses = job.result()
            per_tile[k] = np.stack(poses) if poses else np.zeros((0, NUM_LANDMARKS, 3))
        merged = self._schedule.record(i, per_tile)
        self._found_any = self._found_any or len(merged) > 0
        return merged

    def _detect_tile(self, k: int, phase: int, rgb: np.ndarray, timestamp_ms: int) -> list[np.ndarray]:
        """Poses `(33, 3)` px found by tile k's landmarker of `phase`, in full-frame coordinates."""
        (x0, x1), landmarker = self._spans[k], self._landmarkers[k][phase]
        h = rgb.shape[0]
        tile = np.ascontiguousarray(rgb[:, x0:x1])
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=tile)
        result = landmarker.detect_for_video(image, int(timestamp_ms))
        return [_to_array(p, x1 - x0, h) + np.array([x0, 0.0, 0.0]) for p in result.pose_landmarks]

    def take_landmarkers(self, n: int) -> tuple[list, int]:
        """`n` single-person landmarkers for the follow pass, and the latest timestamp (ms) any of
        them saw (the follow pass's must be later). This source's own are handed over when they track one person each
        (they may still be tracking someone: the follower blanks them first), the rest are
        created; the caller closes them. The source runs no more frames after this."""
        for workers in self._workers:
            for worker in workers:
                worker.shutdown(wait=True)
        self._workers = []
        reused = self._all[:n] if self._max_people == 1 else []
        self._all = self._all[len(reused):]
        options = dataclasses.replace(self._options, num_poses=1)
        with quiet_native_stderr(self._quiet):
            created = [self._create(options) for _ in range(n - len(reused))]
        return reused + created, self._last_ms

    def close(self) -> None:
        for workers in self._workers:
            for worker in workers:
                worker.shutdown(wait=True)
        self._workers = []
        for landmarker in self._all:
            landmarker.close()
        self._all = []


class LegacyPoseSource:
    """At most one person per frame: the legacy `mp.solutions.pose.Pose` in tracking mode."""

    description = "mediapipe legacy Pose (complexity 1), single person"

    def __init__(self, min_confidence: float = MIN_CONFIDENCE, quiet: bool = True):
        import mediapipe as mp

        self._quiet = quiet
        with quiet_native_stderr(quiet):
            self._pose = mp.solutions.pose.Pose(
                static_image_mode=False, model_complexity=1, smooth_landmarks=True,
                min_detection_confidence=min_confidence, min_tracking_confidence=min_confidence)
        self._seen = False

    def __call__(self, rgb: np.ndarray, timestamp_ms: int) -> np.ndarray:
        with quiet_native_stderr(self._quiet and not self._seen):  # as in TasksPoseSource
            result = self._pose.process(np.ascontiguousarray(rgb))
        self._seen = self._seen or result.pose_landmarks is not None
        if result.pose_landmarks is None:
            return np.zeros((0, NUM_LANDMARKS, 3))
        h, w = rgb.shape[:2]
        return _to_array(result.pose_landmarks.landmark, w, h)[None]

    def stream(self, frames: Iterable[tuple[np.ndarray, int]]) -> Iterator[np.ndarray]:
        for rgb, timestamp_ms in frames:
            yield self(rgb, timestamp_ms)

    def close(self) -> None:
        self._pose.close()


def make_pose_source(max_people: int = MAX_PEOPLE, min_confidence: float = MIN_CONFIDENCE,
                     quiet: bool = True, tiles: bool = True, phases: int = PHASES,
                     search_every: int = SEARCH_EVERY, copy_search_every: int = COPY_SEARCH_EVERY) -> PoseSource:
    """The multi-person Tasks source, or the legacy single-person one if it cannot be built.
    `tiles=False` runs one landmarker on the whole frame: about half the time, but people
    under ~1/3 of the frame height are found late or not at all. `phases`: frames worked on
    at once; `search_every`, `copy_search_every`: how often tiles that track nobody are
    searched (TasksPoseSource; the choose pass searches all on every frame it sees)."""
    try:
        return TasksPoseSource(max_people, min_confidence, quiet, tiles, phases=phases, search_every=search_every,
                               copy_search_every=copy_search_every)
    except (ImportError, RuntimeError, ValueError, OSError, AttributeError):
        return LegacyPoseSource(min_confidence, quiet)


@dataclass(frozen=True)
class PersonChoice:
    """Which person a detector followed, for the log.

    person: rank chosen (1 = largest x most persistent); people: tracks found in the clip;
    frames_found: frames of `num_frames` where the chosen person has keypoints;
    first_frame, last_frame: span of the chosen track; scores: pixel-frame score of every track,
    best first (see detectors.tracking).
    """

    person: int
    people: int
    frames_found: int
    num_frames: int
    first_frame: int
    last_frame: int
    scores: tuple[float, ...]

    def summary(self) -> str:
        return (f"person {self.person} of {self.people} tracks, found in {self.frames_found}/"
                f"{self.num_frames} frames (frames {self.first_frame}-{self.last_frame})")


# Keypoints of each candidate: (frame BGR, landmarks (N, 33, 3), boxes (N, 4)) -> (N, 17, 3).
PerPerson = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def blazepose_keypoints(frame: np.ndarray, landmarks: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """BlazePose's own landmarks mapped to the 17 joints: `(N, 33, 3)` -> `(N, 17, 3)` px."""
    return layouts.to_skeleton17(landmarks, "blazepose33")


def follow_person(frames: Iterable[np.ndarray], info: VideoInfo, source: PoseSource,
                  per_person: PerPerson = blazepose_keypoints, person: int | None = None,
                  progress: Callable[[int], None] | None = None,
                  params: tr.TrackingParams = tr.DEFAULT_PARAMS) -> tuple[np.ndarray, np.ndarray, PersonChoice]:
    """Run `source` on every frame, track everyone, keep one person.

    Returns `(T, 17, 3)` px keypoints of the chosen person (zeros where not found),
    `(T, 33, 3)` their raw BlazePose landmarks (likewise), and the `PersonChoice`.
    Raises InputError naming the video when nobody, or fewer than `person` people, is found.
    """
    landmarks: list[np.ndarray] = []
    keypoints: list[np.ndarray] = []
    boxes: list[np.ndarray] = []
    scores: list[np.ndarray] = []
    in_flight: deque[np.ndarray] = deque()  # BGR frames handed to the source, not yet answered

    def rgb_frames() -> Iterator[tuple[np.ndarray, int]]:
        for frame, ms in zip(frames, pc.timestamps(info.fps)):
            in_flight.append(frame)
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), ms

    answers = source.stream(rgb_frames())
    for i in itertools.count():
        try:
            poses = next(answers)
        except StopIteration:
            break
        except ValueError as exc:  # e.g. the frame size changed mid-stream (the message says where)
            raise InputError(str(exc), info.path) from exc
        frame = in_flight.popleft()
        b = tr.boxes_from_points(poses) if len(poses) else np.zeros((0, 4))
        landmarks.append(poses)
        boxes.append(b)
        scores.append(poses[..., 2].mean(axis=1) if len(poses) else np.zeros(0))
        keypoints.append(per_person(frame, poses, b) if len(poses) else np.zeros((0, 17, 3)))
        if progress is not None:
            progress(i + 1)
    num_frames = len(landmarks)
    if num_frames == 0:
        raise InputError("video has no decodable frames", info.path)
    tracks = tr.rank_tracks(tr.link_tracks(boxes, scores, params))
    if not tracks:
        raise InputError(f"no person detected in any of the {num_frames} frames", info.path)
    rank = 1 if person is None else int(person)
    chosen = tr.choose_track(tracks, rank)
    if chosen is None:
        raise InputError(f"person {rank} was asked for, but only {len(tracks)} "
                         f"{'person was' if len(tracks) == 1 else 'people were'} found", info.path)
    out17 = np.zeros((num_frames, 17, 3))
    out33 = np.zeros((num_frames, NUM_LANDMARKS, 3))
    for t, det in zip(chosen.frames, chosen.indices):
        out17[t] = keypoints[t][det]
        out33[t] = landmarks[t][det]
    choice = PersonChoice(person=rank, people=len(tracks), frames_found=len(chosen.frames),
                          num_frames=num_frames, first_frame=chosen.first, last_frame=chosen.last,
                          scores=tuple(round(t.score, 1) for t in tracks))
    return out17, out33, choice


# With `--person all`, people followed in fewer frames than this (0.5 s at 30 fps) are left out:
# the rest of a track the choose pass split in two, whose person a follower ranked above holds.
MIN_FRAMES_EACH = 15


@dataclass(frozen=True)
class FollowedPerson:
    """One person of the follow pass: `(T, 17, 3)` px keypoints and `(T, 33, 3)` px raw
    landmarks (zeros where not found), and whom they are."""

    points: np.ndarray
    landmarks: np.ndarray
    choice: PersonChoice


def choose_then_follow(frames: Iterable[np.ndarray], info: VideoInfo, source: TasksPoseSource,
                       ranks: Sequence[int] | None = None, phases: int = PHASES,
                       progress: Callable[[int], None] | None = None,
                       params: tr.TrackingParams = tr.DEFAULT_PARAMS, quiet: bool = True,
                       every: int | None = None) -> list[FollowedPerson]:
    """Find the people on every `every`-th frame (None: `person_choice.CHOOSE_EVERY`; fewer for
    short clips, `person_choice.choose_stride`) with the tiled `source` (the choose pass, `detectors.person_choice`), then follow the people of `ranks` (1 = largest x most
    persistent; None = everyone found) on every frame, one landmark tracker each
    (`detectors.person_follow`). `frames` (BGR `(H, W, 3)` uint8) are read twice, so they must
    start over when iterated again (a list, `detectors.video.VideoFrames`). `progress(n)` goes
    from 0 to about the number of frames over both passes, the choose pass counted as
    `person_choice.CHOOSE_SHARE` of the work. `source` is used up (closed by the caller).
    Raises InputError naming the video when nobody, or fewer people than a rank, is found."""
    share = pc.CHOOSE_SHARE
    every = pc.choose_stride(len(frames) if hasattr(frames, "__len__") else info.frame_count,
                             pc.CHOOSE_EVERY if every is None else every)
    tracks, sampled = pc.find_people(ST.every_kth(frames, every), info.fps / every, source,
                                     pc.choose_params(params, every),
                                     None if progress is None else lambda n: progress(round(share * ((n - 1) * every + 1))))
    if sampled == 0:
        raise InputError("video has no decodable frames", info.path)
    if not tracks:
        searched = f"the {sampled} frames searched (one in {every})" if every > 1 else f"any of the {sampled} frames"
        raise InputError(f"no person detected in {searched}", info.path)
    every_person = ranks is None
    ranks = list(range(1, len(tracks) + 1)) if ranks is None else [int(r) for r in ranks]
    for rank in ranks:
        if rank > len(tracks):
            raise InputError(f"person {rank} was asked for, but only {len(tracks)} "
                             f"{'person was' if len(tracks) == 1 else 'people were'} found", info.path)
    import mediapipe as mp

    landmarkers, seen_ms = source.take_landmarkers(len(ranks) * phases)
    followers = [pf.PersonFollower(pc.guide_of(tracks[rank - 1], every), info.width, info.height,
                                   landmarkers[k * phases:(k + 1) * phases], mp, seen_ms)
                 for k, rank in enumerate(ranks)]
    after_ms = seen_ms + 2  # room for the black frame a follower may show a landmarker first
    found: list[list[np.ndarray | None]] = [[] for _ in ranks]
    at_least = (sampled - 1) * every + 1  # frames in the clip, at least (the choose pass saw every `every`-th)
    try:
        rgb = ((cv2.cvtColor(f, cv2.COLOR_BGR2RGB), after_ms + ms) for f, ms in zip(frames, pc.timestamps(info.fps)))
        for i, poses in enumerate(pf.follow_people(rgb, followers, phases)):
            for k, pose in enumerate(poses):
                found[k].append(pose)
            if progress is not None:
                progress(round(share * at_least + (1 - share) * (i + 1)))
        if progress is not None:
            progress(len(found[0]))
    finally:
        for follower in followers:
            follower.close()
    scores = tuple(round(t.score * every, 1) for t in tracks)
    people = []
    for rank, poses in zip(ranks, found):
        num_frames = len(poses)
        frames_found = [t for t, p in enumerate(poses) if p is not None]
        out33 = np.zeros((num_frames, NUM_LANDMARKS, 3))
        out17 = np.zeros((num_frames, 17, 3))
        if frames_found:
            out33[frames_found] = np.stack([poses[t] for t in frames_found])
            out17[frames_found] = layouts.to_skeleton17(out33[frames_found], "blazepose33")
        choice = PersonChoice(person=rank, people=len(tracks), frames_found=len(frames_found), num_frames=num_frames,
                              first_frame=frames_found[0] if frames_found else 0,
                              last_frame=frames_found[-1] if frames_found else 0, scores=scores)
        people.append(FollowedPerson(out17, out33, choice))
    if not people[0].choice.num_frames:
        raise InputError("video has no decodable frames on the second reading", info.path)
    if every_person:  # fragments of someone followed already, or glimpses, are nobody's motion
        people = [p for p in people if p.choice.frames_found >= MIN_FRAMES_EACH] or people[:1]
    return people


class BlazePoseDetector:
    """The default detector: BlazePose landmarks of one tracked person, mapped to 17 joints.

    person: 1 = largest x most persistent person (default), 2 = the next, ...
    max_people: people tracked at once per tile; None = as many as the `person` rank asked for
        (1 by default, see MAX_PEOPLE: person 2 and beyond need the people who share a tile
        with someone tracked too, at ~1.65x the cost).
    tiles: split wide frames for the person detector (see TasksPoseSource); False is ~2x faster.
    phases: consecutive frames worked on at once, each tile's trackers taking turns; None = PHASES.
    choose_every: frames between the choose pass's searches (frames it can read twice);
        None = `person_choice.CHOOSE_EVERY`, fewer for short clips (`person_choice.choose_stride`).
    After `detect`, `last_choice` says whom it followed and `last_landmarks` holds their
    `(T, 33, 3)` raw landmarks.
    """

    name = "blazepose"

    def __init__(self, person: int | None = None, max_people: int | None = None,
                 min_confidence: float = MIN_CONFIDENCE, params: tr.TrackingParams = tr.DEFAULT_PARAMS,
                 quiet: bool = True, tiles: bool = True, phases: int | None = None,
                 choose_every: int | None = None):
        self.person = person
        self.choose_every = choose_every
        self.tiles = tiles
        self.phases = PHASES if phases is None else int(phases)
        self.max_people = people_per_tile(person, max_people)
        self.min_confidence = min_confidence
        self.params = params
        self.quiet = quiet
        self.last_choice: PersonChoice | None = None
        self.last_choices: list[PersonChoice] = []
        self.last_landmarks: np.ndarray | None = None

    def detect(self, frames: Iterable[np.ndarray], info: VideoInfo,
               progress: Callable[[int], None] | None = None) -> Keypoints2D:
        """Keypoints of the `person` chosen. Frames that can be read twice (a list,
        `detectors.video.VideoFrames`) are chosen from, then followed (`choose_then_follow`);
        a one-shot iterator has every tile track everyone and the choice made at the end
        (`follow_person`: the way before, about 1.3x the time with people around)."""
        return self._detect(frames, info, progress, [1 if self.person is None else int(self.person)])[0]

    def detect_all(self, frames: Iterable[np.ndarray], info: VideoInfo,
                   progress: Callable[[int], None] | None = None) -> list[Keypoints2D]:
        """Keypoints of every person found, best first (`frames` must be readable twice); after
        it `last_choices` says whom each is."""
        if not ST.can_reread(frames):
            raise ValueError("following every person needs frames that can be read twice")
        return self._detect(frames, info, progress, None)

    def _detect(self, frames: Iterable[np.ndarray], info: VideoInfo, progress: Callable[[int], None] | None,
                ranks: list[int] | None) -> list[Keypoints2D]:
        choose = ST.can_reread(frames)  # else the frames can be read once only: the way before
        source = make_pose_source(self.max_people, self.min_confidence, self.quiet, self.tiles, self.phases,
                                  *((1, 1) if choose else (SEARCH_EVERY, COPY_SEARCH_EVERY)))
        try:
            if choose and isinstance(source, TasksPoseSource):
                people = choose_then_follow(frames, info, source, ranks, self.phases, progress, self.params,
                                            self.quiet, self.choose_every)
            elif ranks is not None and len(ranks) == 1:
                people = [FollowedPerson(*follow_person(frames, info, source, blazepose_keypoints, ranks[0],
                                                        progress, self.params))]
            else:
                raise InputError("following every person needs the mediapipe Tasks API, which did not load", info.path)
        finally:
            source.close()
        self.last_choices = [p.choice for p in people]
        self.last_choice, self.last_landmarks = people[0].choice, people[0].landmarks
        return [Keypoints2D(points=p.points, fps=info.fps, image_size=(info.width, info.height),
                            source=f"blazepose ({source.description}) {info.path.name}: {p.choice.summary()}")
                for p in people]
