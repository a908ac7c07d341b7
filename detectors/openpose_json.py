"""Read and write OpenPose JSON keypoint folders (one `*_keypoints.json` file per frame).

Reading: files are ordered by frame number, the last integer group before `_keypoints` in the
name; the first file is frame 0 of the clip and numbering gaps become frames with confidence 0.
Each file's `people[].pose_keypoints_2d` is a flat list x, y, c, ...; the layout comes from its
length (BODY_25, COCO-18, COCO-17, BlazePose-33; BODY_25B only when `layout="body25b"`, since
it also has 25 keypoints). One person is followed through the clip (see `link_tracks`).

Values: a keypoint with a NaN/Inf coordinate or confidence (or an integer too large for a float)
is missing (confidence 0); a person
whose keypoints are all missing is dropped (an empty frame if alone); confidences are clipped to
[0, 1]; negative and out-of-image coordinates are kept as they are.

Writing: BODY_25 files from 17-joint keypoints via `layouts.skeleton17_to_body25`, so that
reading them back reproduces the 17 joints.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from detectors import layouts as L
from model.keypoints import Keypoints2D
from model.errors import InputError
from model.atomic import write_text_atomic

_SUFFIX = "_keypoints.json"
# Refuse numbering so sparse that the clip would be mostly invented empty frames.
_MAX_MISSING_PER_FILE = 10

# Common video frame sizes (w, h), landscape; portrait versions are tried too.
COMMON_SIZES: tuple[tuple[int, int], ...] = (
    (320, 240), (640, 360), (640, 480), (854, 480), (960, 540), (1024, 576), (1024, 768),
    (1280, 720), (1280, 960), (1920, 1080), (2560, 1440), (3840, 2160), (4096, 2160),
)


@dataclass(frozen=True)
class RawOpenPose:
    """The people of each frame of an OpenPose folder, before selection.

    frames: per frame, a list of `(K, 3)` arrays (px x, y + confidence, cleaned), one per person.
    layout: keypoint layout name. files: the file of each frame (None for a numbering gap).
    """

    frames: list[list[np.ndarray]]
    layout: str
    files: list[Path | None]


def frame_number(path: Path) -> int | None:
    """The last integer group before `_keypoints` in the file name, or None."""
    name = path.name
    if not name.endswith(_SUFFIX):
        return None
    groups = re.findall(r"\d+", name[: -len(_SUFFIX)])
    return int(groups[-1]) if groups else None


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def parse_people(text: str, path: Path) -> list[np.ndarray]:
    """Parse one OpenPose JSON file's text into flat keypoint arrays `(3K,)`, one per person."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"malformed JSON: {e.msg} (column {e.colno})", path, e.lineno) from None
    except (ValueError, RecursionError) as e:  # an integer of > 4300 digits; absurd nesting
        raise InputError(f"malformed JSON: {str(e).split(';')[0]}", path) from None
    if not isinstance(data, dict):
        raise InputError(f"expected a JSON object at top level, got {type(data).__name__}", path)
    people = data.get("people")
    if not isinstance(people, list):
        raise InputError("missing or non-list 'people' field", path)
    out = []
    for i, person in enumerate(people):
        if not isinstance(person, dict):
            raise InputError(f"people[{i}] is {type(person).__name__}, expected an object", path)
        kp = person.get("pose_keypoints_2d")
        if not isinstance(kp, list):
            raise InputError(f"people[{i}].pose_keypoints_2d missing or not a list", path)
        bad = [v for v in kp if not _is_number(v)]
        if bad:
            raise InputError(f"people[{i}].pose_keypoints_2d holds a non-number ({bad[0]!r})", path)
        if not kp:
            continue  # no keypoints: no person
        if len(kp) % 3:
            raise InputError(f"people[{i}].pose_keypoints_2d has {len(kp)} values, not a multiple of 3", path)
        out.append(np.asarray([_to_float(v) for v in kp], dtype=np.float64))
    return out


def _to_float(v: float) -> float:
    """A JSON number as a float; an integer too large for a float is +-inf (so: missing)."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def read_openpose_raw(directory: str | Path, layout: str | None = None) -> RawOpenPose:
    """Read every frame's people from an OpenPose folder (no person selection)."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError("OpenPose folder not found" if not d.exists() else "not a folder", d)
    if layout is not None and layout not in L.LAYOUTS:
        raise InputError(f"unknown layout {layout!r}; known: {', '.join(L.LAYOUTS)}", d)
    numbered: dict[int, Path] = {}
    for f in sorted(d.glob(f"*{_SUFFIX}")):
        n = frame_number(f)
        if n is None:
            raise InputError("no frame number before '_keypoints' in the file name", f)
        if n in numbered:
            raise InputError(f"frame number {n} also used by {numbered[n].name}", f)
        numbered[n] = f
    if not numbered:
        raise InputError(f"no *{_SUFFIX} files in folder", d)
    first, last = min(numbered), max(numbered)
    span = last - first + 1
    if span - len(numbered) > _MAX_MISSING_PER_FILE * len(numbered):
        raise InputError(
            f"frame numbers run from {first} to {last} but there are only {len(numbered)} files", d)

    frames: list[list[np.ndarray]] = []
    files: list[Path | None] = []
    for n in range(first, last + 1):
        f = numbered.get(n)
        files.append(f)
        if f is None:
            frames.append([])
            continue
        try:
            text = f.read_text(encoding="utf-8-sig")  # tolerate a BOM (Windows tools)
        except (OSError, UnicodeDecodeError) as e:
            raise InputError(f"cannot read: {e}", f) from None
        people = []
        for flat in parse_people(text, f):
            k = flat.size // 3
            if layout is None:
                try:
                    layout = L.detect_layout(k)
                except ValueError as e:
                    raise InputError(str(e), f) from None
            elif k != L.LAYOUTS[layout]:
                raise InputError(f"{k} keypoints per person, but the clip's layout {layout} has "
                                 f"{L.LAYOUTS[layout]}", f)
            p = L.clean_points(flat.reshape(k, 3))
            if np.any(p[:, 2] > 0):
                people.append(p)
        frames.append(people)
    if layout is None:
        raise InputError(f"no person in any of the {len(numbered)} files", d)
    return RawOpenPose(frames=frames, layout=layout, files=files)


# ---------------------------------------------------------------- person tracking (pure)

@dataclass
class Track:
    """One person followed across frames: `members[t]` is their index in frame t's people."""

    members: dict[int, int] = field(default_factory=dict)
    last: np.ndarray | None = None  # (K, 3) keypoints at the last frame seen
    score: float = 0.0  # sum over frames of the person's size (px)

    @property
    def last_frame(self) -> int:
        return max(self.members)


def person_size(p: np.ndarray) -> float:
    """Bounding-box diagonal (px) of the confident keypoints of `(K, 3)`; 0 if fewer than 2."""
    xy = p[p[:, 2] > 0, :2]
    if len(xy) < 2:
        return 0.0
    return float(np.linalg.norm(xy.max(axis=0) - xy.min(axis=0)))


def person_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (px) over keypoints confident in both `(K, 3)`; centroid distance if none."""
    both = (a[:, 2] > 0) & (b[:, 2] > 0)
    if np.any(both):
        return float(np.mean(np.linalg.norm(a[both, :2] - b[both, :2], axis=1)))
    ca = a[a[:, 2] > 0, :2].mean(axis=0)
    cb = b[b[:, 2] > 0, :2].mean(axis=0)
    return float(np.linalg.norm(ca - cb))


def link_tracks(frames: Sequence[Sequence[np.ndarray]], max_gap: int = 30,
                gate: float = 0.5) -> list[Track]:
    """Link people across frames into tracks by proximity.

    Each frame's people are matched one-to-one (Hungarian) to tracks seen in the last `max_gap`
    frames; the cost is `person_distance / size` (size = larger of the two boxes) and a match
    needs cost <= gate * (1 + 0.1 * (gap - 1)) (people move further across longer gaps).
    Unmatched people start new tracks. Tracks are returned best first: by score (sum of the
    person's size over the frames they appear in: large and persistent), then first frame.
    """
    tracks: list[Track] = []
    for t, people in enumerate(frames):
        if not people:
            continue
        active = [tr for tr in tracks if t - tr.last_frame <= max_gap]
        cost = np.full((len(people), len(active)), np.inf)
        for i, p in enumerate(people):
            for j, tr in enumerate(active):
                size = max(person_size(p), person_size(tr.last), 1.0)
                c = person_distance(p, tr.last) / size
                if c <= gate * (1.0 + 0.1 * (t - tr.last_frame - 1)):
                    cost[i, j] = c
        matched: set[int] = set()
        if active:
            finite = np.where(np.isfinite(cost), cost, 1e9)
            for i, j in zip(*linear_sum_assignment(finite)):
                if np.isfinite(cost[i, j]):
                    active[j].members[t] = i
                    active[j].last = people[i]
                    active[j].score += person_size(people[i])
                    matched.add(int(i))
        for i, p in enumerate(people):
            if i not in matched:
                tracks.append(Track(members={t: i}, last=p, score=person_size(p)))
    return sorted(tracks, key=lambda tr: (-tr.score, min(tr.members)))


def select_person(frames: Sequence[Sequence[np.ndarray]], num_keypoints: int,
                  person: int | None = None) -> np.ndarray:
    """`(T, K, 3)` keypoints of one tracked person (`person`-th best track, 0 = best/default).

    Frames where that person is absent have confidence 0. Raises IndexError if there are not
    that many tracks (ValueError if no people at all).
    """
    tracks = link_tracks(frames)
    if not tracks:
        raise ValueError("no person in any frame")
    k = 0 if person is None else person
    if not 0 <= k < len(tracks):
        raise IndexError(f"person {k} requested but only {len(tracks)} people were tracked")
    out = np.zeros((len(frames), num_keypoints, 3))
    for t, i in tracks[k].members.items():
        out[t] = frames[t][i]
    return out


def infer_image_size(points: np.ndarray) -> tuple[int, int]:
    """A frame size (w, h) px containing every confident keypoint of `(..., 3)`.

    OpenPose JSON does not store the frame size. This picks the smallest-area common video size
    (landscape or portrait; landscape on ties) whose frame holds the largest x and y; beyond
    4K it uses the extent rounded up to a multiple of 16. It is a guess: pass the real size when
    known.
    """
    p = points.reshape(-1, 3)
    xy = p[p[:, 2] > 0, :2]
    max_x = float(xy[:, 0].max()) if len(xy) else 0.0
    max_y = float(xy[:, 1].max()) if len(xy) else 0.0
    candidates = [s for w, h in COMMON_SIZES for s in ((w, h), (h, w))]
    fits = [(w * h, i, (w, h)) for i, (w, h) in enumerate(candidates) if max_x < w and max_y < h]
    if fits:
        return min(fits)[2]
    # Integer arithmetic: for huge extents float rounding would give a frame no larger than v.
    up = lambda v: -(-(math.floor(v) + 1) // 16) * 16  # noqa: E731
    return up(max_x), up(max_y)


def read_openpose_dir(directory: str | Path, fps: float, image_size: tuple[int, int] | None = None,
                      person: int | None = None, layout: str | None = None) -> Keypoints2D:
    """Read an OpenPose JSON folder into 17-joint `Keypoints2D` for one person.

    fps: frame rate of the source video (OpenPose JSON does not store it).
    image_size: (w, h) px; inferred by `infer_image_size` when None.
    person: which tracked person (0 = largest and most persistent, the default).
    layout: force a layout (needed for "body25b"); default from the keypoint count.
    """
    d = Path(directory)
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps!r}", d)
    if person is not None and person < 0:
        raise InputError(f"person must be >= 0, got {person}", d)
    if image_size is not None:
        try:
            w, h = (float(v) for v in image_size)
        except (TypeError, ValueError):
            raise InputError(f"image_size must be (width, height), got {image_size!r}", d) from None
        if not (w >= 1 and h >= 1 and math.isfinite(w) and math.isfinite(h)):
            raise InputError(f"image_size must be positive, got {image_size!r}", d)
    raw = read_openpose_raw(d, layout)
    try:
        pts = select_person(raw.frames, L.LAYOUTS[raw.layout], person)
    except IndexError as e:
        raise InputError(str(e), d) from None
    except ValueError as e:
        raise InputError(str(e), d) from None
    # A joint derived from huge (finite) keypoints can overflow to Inf: that joint is missing.
    points17 = L.clean_points(L.to_skeleton17(pts, raw.layout))
    inferred = image_size is None
    # The frame holds every detection, not just the followed person's: guess from all of them.
    everyone = np.concatenate([p for people in raw.frames for p in people])
    size = infer_image_size(everyone) if image_size is None else (int(image_size[0]), int(image_size[1]))
    note = f", image size {size[0]}x{size[1]} guessed" if inferred else ""
    return Keypoints2D(points=points17, fps=float(fps), image_size=size,
                       source=f"OpenPose {raw.layout} JSON {d}{note}")


def _frame_json(points25: np.ndarray) -> str:
    """OpenPose-style JSON of one frame from BODY_25 `(25, 3)`; no person when all missing."""
    people = []
    if np.any(points25[:, 2] > 0):
        people.append({
            "person_id": [-1],
            "pose_keypoints_2d": [float(v) for v in points25.reshape(-1)],
            "face_keypoints_2d": [], "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": [],
            "pose_keypoints_3d": [], "face_keypoints_3d": [], "hand_left_keypoints_3d": [],
            "hand_right_keypoints_3d": [],
        })
    return json.dumps({"version": 1.3, "people": people}, separators=(",", ":"))


def write_openpose_dir(kp: Keypoints2D, directory: str | Path, stem: str | None = None) -> list[Path]:
    """Write `kp` as BODY_25 OpenPose JSON, `{stem}_{frame:012d}_keypoints.json` per frame.

    stem defaults to the folder's name. A new folder is written in a temporary sibling and
    renamed into place; into an existing folder each file is written atomically (refused if it
    already holds other `*_keypoints.json` files, which a later read would mix in).
    Returns the written paths.
    """
    d = Path(directory)
    stem = d.name if stem is None else stem
    if not stem or any(sep in stem for sep in ("/", os.sep, os.altsep) if sep):
        raise InputError(f"file name stem {stem!r} would write outside the folder", d)  # e.g. "../x"
    body25 = L.skeleton17_to_body25(kp.points)
    names = [f"{stem}_{t:012d}{_SUFFIX}" for t in range(body25.shape[0])]
    if d.exists():
        if not d.is_dir():
            raise InputError("output path exists and is not a folder", d)
        stale = sorted(set(p.name for p in d.glob(f"*{_SUFFIX}")) - set(names))
        if stale:
            raise InputError(f"folder already holds {len(stale)} other *{_SUFFIX} files "
                             f"(e.g. {stale[0]}); write into an empty folder", d)
        for name, frame in zip(names, body25):
            write_text_atomic(d / name, _frame_json(frame))
    else:
        d.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{d.name}.", suffix=".tmp", dir=d.parent))
        try:
            for name, frame in zip(names, body25):
                (tmp / name).write_text(_frame_json(frame), encoding="utf-8")
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700
            os.replace(tmp, d)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
    return [d / n for n in names]
