"""Follow chosen people through a clip: one BlazePose landmark tracker each, on a crop around them.

The choose pass (`detectors.person_choice`) says where each chosen person is on every k-th
frame (their `Guide`). This pass runs one landmarker per person on every frame, on a sliding
crop: a column span as wide as a tile (`tracking.tile_spans`: the frame height for wide frames,
the whole width otherwise), full height, moved along with the person. The person detector inside
the landmarker then sees them at the scale the tiles gave it (people a third of a 16:9 frame
high are found), and the landmark model sees the same pixels as on a fixed tile; what is saved
is every tracker and search spent on the people nobody asked for.

Following one person, not whoever the landmarker finds:
- the crop follows the person once they drift more than RECENTRE of its width from its centre,
  by at most STEP of its width a frame (the landmarker tracks from where it saw the person last,
  in crop coordinates: a move of a fifth of the crop at once lost the Sports2D man), and jumps
  only when they reach its edge;
- while the landmarker tracks nobody it runs its person detector, on a crop centred on the
  guide box with everything outside that box (grown by MASK_MARGIN of its height) blacked out,
  so that it finds the chosen person and not a neighbour in the same crop;
- every pose is checked against the guide box where the choose pass saw the person (within a
  stride of the frame), and against the last pose kept (MATCH_DIST box heights, plus GAP_GROWTH
  per frame between: the choose pass's own track of the Sports2D man once jumped to the woman
  mid-flip): a pose elsewhere is someone else, dropped, and the landmarker is made to forget it
  (a black frame: it then detects afresh on the next one);
- frames where the guide has nobody and the person has not been seen for LOST_REACH frames are
  not run at all (before someone walks in, after they leave).

Work is spread like TasksPoseSource's: `phases` landmarkers per person take alternate frames,
each on a thread of its own, so up to `phases` frames are in flight at once. Each landmarker's
crop depends only on its own earlier answers and the guide, never on timing, so runs repeat.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from detectors import tracking as tr

NUM_LANDMARKS = 33
RECENTRE = 0.1  # move the crop when the person's centre is this far (share of its width) off its centre,
STEP = 0.04  # by at most this share of its width per frame (the landmarker tracks through small moves)
MASK_MARGIN = 0.5  # re-finding: keep the guide box grown by this share of its height, black the rest
MATCH_DIST = 1.0  # a pose is the guided person if its box centre is within this many box heights...
MATCH_IOU = 0.2  # ...or its box overlaps the guide box this much
SAME_IOU = 0.5  # two followers' poses overlapping this much are one person
TAKEN_IOU = 0.3  # a lost person is not looked for where their guide overlaps someone followed this much
LOST_REACH = 30  # frames after the last sighting that a person is still looked for without a guide
GAP_GROWTH = 0.1  # a pose may be this many box heights further from the last one kept per frame between


@dataclass(frozen=True)
class Guide:
    """Where the choose pass saw one person: boxes `(n, 4)` px (x0, y0, x1, y1) at video frames
    `(n,)`, increasing; `reach` is the choose pass's stride in frames."""

    frames: np.ndarray
    boxes: np.ndarray
    reach: int = 1

    def box_at(self, i: int) -> np.ndarray | None:
        """The person's box `(4,)` px at frame i: linear between the sightings either side when
        they are at most 2 reach apart, else the nearest sighting within reach, else None."""
        f = self.frames
        j = int(np.searchsorted(f, i))
        if j < len(f) and f[j] == i:
            return self.boxes[j]
        before, after = j - 1 >= 0, j < len(f)
        if before and after and f[j] - f[j - 1] <= 2 * self.reach:
            w = (i - f[j - 1]) / (f[j] - f[j - 1])
            return (1 - w) * self.boxes[j - 1] + w * self.boxes[j]
        near = [k for k, ok in ((j - 1, before), (j, after)) if ok and abs(int(f[k]) - i) <= self.reach]
        return self.boxes[min(near, key=lambda k: abs(int(f[k]) - i))] if near else None


def same_person(box: np.ndarray, guide: np.ndarray, gap: int = 0) -> bool:
    """Whether a pose's box `(4,)` px is the person the box `(4,)` px says is there: the guide's
    box at that frame (gap 0), or the last one kept, `gap` frames before."""
    h = max(box[3] - box[1], guide[3] - guide[1], 1e-6)
    dist = np.linalg.norm(0.5 * (box[:2] + box[2:]) - 0.5 * (guide[:2] + guide[2:])) / h
    return bool(dist <= MATCH_DIST + GAP_GROWTH * gap or tr.box_iou(box[None], guide[None])[0, 0] >= MATCH_IOU)


@dataclass
class _Landmarker:
    """One of a person's landmarkers (one phase): where its crop is and what it last saw."""

    landmarker: object
    worker: ThreadPoolExecutor
    x0: int = 0  # crop columns x0 .. x0 + side
    tracking: bool = False  # its last answer was the person (it tracks them on)
    forget: bool = True  # it may track someone else (its last answer, or handed over so): blank it first
    last_ms: int = -1  # timestamp of the latest image it saw


@dataclass(frozen=True)
class _Job:
    x0: int
    mask: np.ndarray | None  # (4,) px box to keep (re-finding), None: the whole crop
    forget: bool


class PersonFollower:
    """One person's landmarkers. `plan(i)` says how frame i is run (None: not at all),
    `submit(i, job, rgb, ms)` starts it on the phase's thread, `record(i, pose)` takes the
    answer and returns the pose `(33, 3)` px kept for frame i, or None."""

    def __init__(self, guide: Guide, width: int, height: int, landmarkers: Sequence[object], mp_module,
                 seen_ms: int = -1):
        self.guide = guide
        self.width, self.height = int(width), int(height)
        (x0, x1), *_ = tr.tile_spans(width, height)
        self.side = int(x1 - x0)
        self._mp = mp_module
        self._phases = [_Landmarker(lm, ThreadPoolExecutor(max_workers=1), last_ms=int(seen_ms)) for lm in landmarkers]
        self._last: tuple[int, np.ndarray] | None = None  # (frame, box) of the latest pose kept
        self._previous: tuple[int, np.ndarray] | None = None  # the one before it

    def _centred(self, cx: float) -> int:
        return int(round(min(max(cx - self.side / 2, 0), self.width - self.side)))

    def plan(self, i: int, taken: Sequence[np.ndarray] = ()) -> _Job | None:
        """How frame i is run; `taken`: the latest boxes `(4,)` px of the people that followers
        ranked above this one hold (it does not go looking for someone already followed)."""
        ph = self._phases[i % len(self._phases)]
        if ph.tracking and self._last is not None:
            box = self._last[1]
            cx = 0.5 * (box[0] + box[2])
            target = self._centred(cx)
            cut = box[0] < ph.x0 + 1 and ph.x0 > 0 or box[2] > ph.x0 + self.side - 1 and ph.x0 + self.side < self.width
            if cut:
                ph.x0 = target
            elif abs(target - ph.x0) > RECENTRE * self.side:
                step = int(round(STEP * self.side))
                ph.x0 += int(np.clip(target - ph.x0, -step, step))
            return _Job(ph.x0, None, False)
        guide = self.guide.box_at(i)
        if guide is None and self._last is not None and i - self._last[0] <= LOST_REACH:
            guide = self._last[1]
        if guide is None or any(tr.box_iou(guide[None], box[None])[0, 0] > TAKEN_IOU for box in taken):
            return None
        ph.x0 = self._centred(0.5 * (guide[0] + guide[2]))
        return _Job(ph.x0, guide, ph.forget)

    def submit(self, i: int, job: _Job, rgb: np.ndarray, timestamp_ms: int) -> Future:
        ph = self._phases[i % len(self._phases)]
        return ph.worker.submit(self._run, ph, job, rgb, int(timestamp_ms))

    def _run(self, ph: _Landmarker, job: _Job, rgb: np.ndarray, timestamp_ms: int) -> np.ndarray | None:
        """The pose `(33, 3)` px (frame coordinates) the landmarker finds in the job's crop."""
        crop = rgb[:, job.x0:job.x0 + self.side]
        if job.forget and timestamp_ms - 1 > ph.last_ms:  # a black frame first: it loses whom it tracked
            blank = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=np.zeros_like(crop))
            ph.landmarker.detect_for_video(blank, timestamp_ms - 1)
        ph.last_ms = timestamp_ms
        if job.mask is not None:
            m = job.mask
            grow = MASK_MARGIN * (m[3] - m[1])
            x0, x1 = (int(np.clip(v - job.x0, 0, self.side)) for v in (m[0] - grow, m[2] + grow))
            y0, y1 = (int(np.clip(v, 0, self.height)) for v in (m[1] - grow, m[3] + grow))
            kept = np.zeros_like(crop)
            kept[y0:y1, x0:x1] = crop[y0:y1, x0:x1]
            crop = kept
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=np.ascontiguousarray(crop))
        result = ph.landmarker.detect_for_video(image, timestamp_ms)
        if not result.pose_landmarks:
            return None
        pose = np.array([[lm.x * self.side, lm.y * self.height, lm.visibility] for lm in result.pose_landmarks[0]])
        return pose + np.array([job.x0, 0.0, 0.0])

    def record(self, i: int, pose: np.ndarray | None) -> np.ndarray | None:
        ph = self._phases[i % len(self._phases)]
        ph.forget = False
        if pose is None:
            ph.tracking = False
            return None
        box = tr.boxes_from_points(pose[None])[0]
        guide = self.guide.box_at(i)
        last = self._last
        if (guide is not None and not same_person(box, guide)) or (
                last is not None and i - last[0] <= LOST_REACH and not same_person(box, last[1], i - last[0])):
            ph.tracking, ph.forget = False, True
            return None
        ph.tracking = True
        self._previous, self._last = self._last, (i, box)
        return pose

    def holding(self, i: int) -> np.ndarray | None:
        """The box `(4,)` px of the latest pose kept if it is at most LOST_REACH frames before
        frame i, else None."""
        return None if self._last is None or i - self._last[0] > LOST_REACH else self._last[1]

    def drop(self, i: int) -> None:
        """Frame i's pose was someone a follower ranked above this one holds: forget it (and
        whom the landmarker tracks), as if it had been someone else."""
        ph = self._phases[i % len(self._phases)]
        ph.tracking, ph.forget = False, True
        if self._last is not None and self._last[0] == i:
            self._last = self._previous

    def close(self) -> None:
        """Stop the threads and close the landmarkers."""
        for ph in self._phases:
            ph.worker.shutdown(wait=True)
            ph.landmarker.close()


def follow_people(frames: Iterable[tuple[np.ndarray, int]], followers: Sequence[PersonFollower],
                  phases: int) -> Iterator[list[np.ndarray | None]]:
    """Per frame of `(RGB frame (H, W, 3) uint8, timestamp ms)`, in order: each follower's pose
    `(33, 3)` px or None; up to `phases` frames in flight.

    `followers` are in rank order. Two of them can come to follow one person (the choose pass
    may split someone's track in two, say at a flip, and each part's follower tracks them on):
    a pose that is the same person as one kept by a follower ranked above is dropped, and a
    follower that has lost its person does not look for them where one ranked above is."""
    pending: deque[tuple[int, list[Future | None]]] = deque()

    def collect(i: int, jobs: list[Future | None]) -> list[np.ndarray | None]:
        poses: list[np.ndarray | None] = []
        kept: list[np.ndarray] = []
        for f, job in zip(followers, jobs):
            pose = None if job is None else f.record(i, job.result())
            if pose is not None:
                box = tr.boxes_from_points(pose[None])[0]
                if any(tr.box_iou(box[None], b[None])[0, 0] > SAME_IOU for b in kept):
                    f.drop(i)
                    pose = None
                else:
                    kept.append(box)
            poses.append(pose)
        return poses

    for i, (rgb, ms) in enumerate(frames):
        while len(pending) >= max(1, phases):
            yield collect(*pending.popleft())
        jobs: list[Future | None] = []
        taken: list[np.ndarray] = []
        for f in followers:
            job = f.plan(i, taken)
            jobs.append(None if job is None else f.submit(i, job, rgb, ms))
            held = f.holding(i)
            if held is not None:
                taken.append(held)
        pending.append((i, jobs))
    while pending:
        yield collect(*pending.popleft())
