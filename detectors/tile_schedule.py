"""Which BlazePose tile landmarkers run on which frame of a video (pure logic, no models).

A wide frame is cut into overlapping square tiles (`tracking.tile_spans`), each with its own
landmarkers. A landmarker that tracks someone pays for the landmark model on a crop around their
last pose; one that tracks nobody runs the person detector on its whole tile, which costs about
as much (32 vs 40 ms/frame on one core of this machine). Running every tile on every frame pays
for both everywhere, and tracks a person in the overlap twice (`merge_tile_poses` keeps one
pose: uncut first, then the more confident). This schedule runs a tile only where it is worth it:

- a tile whose pose was kept in its latest answers (it is the best view of someone) tracks on;
  one whose person is kept from another tile (a copy) stops;
- a tile that holds nothing but copies (as many as it may track, `max_people`) cannot find
  anyone new (its landmarker tracks the copy rather than detect), so it is searched on every
  `copy_search_every`-th frame only, to hand the person over should it come to see them whole;
- other tiles that are the best view of nobody are searched on every `search_every`-th frame;
- every tile whose span holds the last position of someone lost in the last `lost_grace`
  frames is searched on every frame, until someone is tracked there again (on the Sports2D clip
  the man is lost for a few frames mid-flip; without this his track broke in two there).

A person stays with the tile that had them in the previous frame unless another tile sees them
uncut where that one cuts them (`merge_tile_poses_by_tile(preferred=...)`): each tile smooths
on its own, and handing someone back and forth between tiles on alternate frames jitters. On
the Sports2D man moved to the middle of the frame, across both tiles (`bench_detector.py
--shift-x 241`): 47.8 ms/frame before these rules, 31.3 after, one track instead of two, jitter
p95 47.1 -> 31.9 px/frame^2.

Someone walking from one tile into the next needs no rule of their own: the tile they leave
tracks them past its edge (a cut pose) until the next one's search finds them whole, and the
merge then prefers that view. (A rule that searched a tile on every frame while someone's centre
was inside it cost 7 % on the Sports2D clip and found no frame more.)

Every decision depends only on frame numbers and answers already collected, never on timing,
so runs repeat exactly.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from detectors import tracking as tr


class TileSchedule:
    """Per tile k (index into `spans`): `runs(k, i)` says whether frame i goes to it,
    `record(i, per_tile)` takes frame i's answers and returns the merged poses `(N, K, 3)` px.
    Answers must be recorded in frame order; `phases` is how many landmarkers take turns per tile."""

    def __init__(self, spans: Sequence[tuple[int, int]], width: int, phases: int, max_people: int,
                 search_every: int, copy_search_every: int, lost_grace: int):
        self.spans = [(int(x0), int(x1)) for x0, x1 in spans]
        self.width = int(width)
        self.max_people = int(max_people)
        self.search_every = max(1, int(search_every))
        self.copy_search_every = max(1, int(copy_search_every))
        self.lost_grace = max(0, int(lost_grace))
        # Per tile, over its latest `phases` answers: was one of its poses kept? ([True]: search first)
        self._kept = [deque([True], maxlen=max(1, int(phases))) for _ in self.spans]
        self._full_of_copies = [False] * len(self.spans)  # latest answer: max_people copies, none kept
        self._boxes = np.zeros((0, 4))  # boxes of the poses kept in the latest frame
        self._previous_tiles: set[int] = set()  # tiles those poses came from
        self._lost: list[tuple[float, int]] = []  # (centre x px, frame) of people lost lately
        self._points = 0  # keypoints per pose, from the answers

    def tracking(self, k: int) -> bool:
        return any(self._kept[k])

    def runs(self, k: int, i: int) -> bool:
        if self.tracking(k):
            return True
        if i % (self.copy_search_every if self._full_of_copies[k] else self.search_every) == 0:
            return True
        x0, x1 = self.spans[k]
        return any(x0 <= x < x1 and i - lost_at <= self.lost_grace for x, lost_at in self._lost)

    def record(self, i: int, per_tile: dict[int, np.ndarray]) -> np.ndarray:
        """Frame i's poses `(N_k, K, 3)` px from each tile that ran (`runs`; `(0, K, 3)` where it
        found nobody) -> merged poses."""
        # Points per pose from the answers (every tile runs on frame 0, so it is known from then
        # on, also for frames where no tile ran).
        self._points = next((p.shape[1] for p in per_tile.values()), self._points)
        empty = np.zeros((0, self._points, 3))
        poses, tiles = tr.merge_tile_poses_by_tile([per_tile.get(k, empty) for k in range(len(self.spans))],
                                                   self.spans, self.width, preferred=self._previous_tiles)
        self._previous_tiles = set(tiles.tolist())
        for k, answer in per_tile.items():
            kept = bool((tiles == k).any())
            self._kept[k].append(kept)
            self._full_of_copies[k] = not kept and len(answer) >= self.max_people
        self._update_lost(i, tr.boxes_from_points(poses) if len(poses) else np.zeros((0, 4)))
        return poses

    def _update_lost(self, i: int, boxes: np.ndarray) -> None:
        """People of the previous frame with no pose around their centre now become lost; lost
        people are forgotten once a pose covers their last centre, or `lost_grace` frames on."""
        def covered(x: float) -> bool:
            return bool(np.any((boxes[:, 0] <= x) & (x <= boxes[:, 2])))

        previous = (self._boxes[:, 0] + self._boxes[:, 2]) / 2
        self._lost = [(x, at) for x, at in self._lost if i - at <= self.lost_grace and not covered(x)]
        self._lost += [(float(x), i) for x in previous if not covered(x)]
        self._boxes = boxes
