"""Follow people across frames from per-frame person boxes, and pick one of them.

Pure functions on arrays, no video. Boxes are `(N, 4)` pixels `x0, y0, x1, y1` (x right,
y down). The clip is processed offline (all frames known), which lets the choice of person use
the whole clip: the chosen person is the track with the largest sum of box heights over its
frames ("pixel-frames"), so a person counts more the larger and the longer they are seen; a
tiny far figure or a few-frame false detection ranks low.

Linking (`link_tracks`) is greedy per frame with an optimal assignment (Hungarian, scipy):
each live track predicts its box at the new frame from its recent boxes (robust constant
velocity: medians, so one glitched detection does not throw the track off), and is matched to
the detection with the best combined overlap / centre-distance cost inside a gate. A track
survives `max_gap` frames without a match (occlusion, missed detections), its gate widening
with the gap. Fragments that the prediction could not follow (a flip: the body's box jumps
and changes size within a few frames) are then stitched end to start (`stitch_tracks`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True)
class TrackingParams:
    """Gates of the linker. Distances are in units of the track's box height.

    max_gap: frames a track may go unmatched and still be continued.
    min_iou: a detection overlapping the predicted box at least this much is a candidate...
    max_centre_dist: ...as is one whose centre is this close (at a 1-frame gap)...
    gap_growth: ...plus this much per extra frame of gap.
    max_size_ratio: heights differing by more than this factor never match (3: a tucked
        flip is a third of the standing height). Within it, the cost adds |log ratio|.
    duplicate_iou: detections in one frame overlapping more than this are one person.
    history: recent observations used to predict a track's next box.
    stitch_dist: after linking, a track that ends and one that starts at most `max_gap`
        frames later are joined when the start box is this close to the end box (plus
        `gap_growth` per frame of gap): fast erratic motion (a flip) outruns the prediction
        but leaves two fragments that abut. Best pairs first, each end and start used once.
    """

    max_gap: int = 15
    min_iou: float = 0.3
    max_centre_dist: float = 0.5
    gap_growth: float = 0.05
    max_size_ratio: float = 3.0
    duplicate_iou: float = 0.6
    history: int = 5
    stitch_dist: float = 1.5


DEFAULT_PARAMS = TrackingParams()


def params_for_stride(params: TrackingParams, stride: int) -> TrackingParams:
    """The same limits in video time when the detector runs on every `stride`-th frame only
    (`--detect-fps`): a gap of `max_gap` video frames is fewer detections, and one detection
    step covers `stride` frames of motion."""
    if stride <= 1:
        return params
    return replace(params, max_gap=max(1, math.ceil(params.max_gap / stride)),
                   max_centre_dist=params.max_centre_dist * stride, gap_growth=params.gap_growth * stride)


@dataclass
class Track:
    """One person across frames: at `frames[i]` it is detection `indices[i]` with `boxes[i]`."""

    frames: list[int] = field(default_factory=list)
    indices: list[int] = field(default_factory=list)
    boxes: list[np.ndarray] = field(default_factory=list)

    @property
    def first(self) -> int:
        return self.frames[0]

    @property
    def last(self) -> int:
        return self.frames[-1]

    @property
    def score(self) -> float:
        """Sum of box heights over the track's frames (pixel-frames): size x persistence."""
        return float(sum(b[3] - b[1] for b in self.boxes))

    def index_at(self, num_frames: int) -> np.ndarray:
        """`(num_frames,)` detection index per frame, -1 where the track has none."""
        out = np.full(num_frames, -1, dtype=np.int64)
        out[np.asarray(self.frames, dtype=np.int64)] = self.indices
        return out


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union `(N, M)` of boxes `a (N, 4)` and `b (M, 4)`."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def boxes_from_points(points: np.ndarray, min_confidence: float = 0.0) -> np.ndarray:
    """Bounding boxes `(N, 4)` of keypoints `(N, K, 3)` (px + confidence) whose confidence is
    above `min_confidence`; all keypoints of a pose when none is."""
    points = np.asarray(points, dtype=np.float64)
    out = np.zeros((points.shape[0], 4))
    for i, p in enumerate(points):
        use = p[p[:, 2] > min_confidence]
        if len(use) == 0:
            use = p
        out[i] = (use[:, 0].min(), use[:, 1].min(), use[:, 0].max(), use[:, 1].max())
    return out


def suppress_duplicates(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices (ascending) of the boxes kept by non-maximum suppression: a box overlapping a
    higher-scored kept box by more than `iou_threshold` is a duplicate of that person."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    iou = box_iou(boxes, boxes)
    kept: list[int] = []
    for i in order:
        if all(iou[i, k] <= iou_threshold for k in kept):
            kept.append(int(i))
    return np.array(sorted(kept), dtype=np.int64)


def predict_box(track: Track, frame: int, history: int) -> np.ndarray:
    """The box `(4,)` the track is expected to have at `frame`: median height and width of its
    last `history` boxes, centre moved at their median velocity (px per frame)."""
    boxes = np.asarray(track.boxes[-history:])
    t = np.asarray(track.frames[-history:], dtype=np.float64)
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    size = np.median(boxes[:, 2:] - boxes[:, :2], axis=0)
    if len(t) >= 2:
        velocity = np.median(np.diff(centres, axis=0) / np.diff(t)[:, None], axis=0)
    else:
        velocity = np.zeros(2)
    centre = np.median(centres + velocity * (frame - t)[:, None], axis=0)
    return np.concatenate([centre - size / 2, centre + size / 2])


def _match_cost(pred: np.ndarray, dets: np.ndarray, gap: int, p: TrackingParams) -> np.ndarray:
    """`(M,)` cost of giving each detection to a track predicted at `pred`; inf outside the gate."""
    h = max(pred[3] - pred[1], 1e-6)
    iou = box_iou(pred[None], dets)[0]
    dist = np.linalg.norm(0.5 * (dets[:, :2] + dets[:, 2:]) - 0.5 * (pred[:2] + pred[2:]), axis=1) / h
    ratio = np.maximum(dets[:, 3] - dets[:, 1], 1e-6) / h
    gate_dist = p.max_centre_dist + p.gap_growth * (gap - 1)
    ok = ((iou >= p.min_iou) | (dist <= gate_dist)) & (np.abs(np.log(ratio)) <= np.log(p.max_size_ratio))
    return np.where(ok, (1.0 - iou) + dist + np.abs(np.log(ratio)), np.inf)


def link_tracks(boxes_per_frame: Sequence[np.ndarray], scores_per_frame: Sequence[np.ndarray],
                params: TrackingParams = DEFAULT_PARAMS) -> list[Track]:
    """Link per-frame detections into tracks.

    boxes_per_frame[t]: `(N_t, 4)` px boxes of frame t (N_t may be 0);
    scores_per_frame[t]: `(N_t,)` detection confidence, used to drop duplicates.
    Returns tracks in order of first appearance; every kept detection is in exactly one track.
    """
    live: list[Track] = []
    done: list[Track] = []
    for t, (boxes, scores) in enumerate(zip(boxes_per_frame, scores_per_frame, strict=True)):
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        finite = np.all(np.isfinite(boxes), axis=1) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        cand = np.flatnonzero(finite)
        cand = cand[suppress_duplicates(boxes[cand], np.asarray(scores)[cand], params.duplicate_iou)]
        # retire tracks unmatched for longer than max_gap
        still = [tr for tr in live if t - tr.last <= params.max_gap]
        done += [tr for tr in live if t - tr.last > params.max_gap]
        live = still
        matched: set[int] = set()
        if live and len(cand):
            cost = np.stack([_match_cost(predict_box(tr, t, params.history), boxes[cand],
                                         t - tr.last, params) for tr in live])
            finite_cost = np.where(np.isfinite(cost), cost, 1e9)
            rows, cols = linear_sum_assignment(finite_cost)
            for r, c in zip(rows, cols):
                if np.isfinite(cost[r, c]):
                    det = int(cand[c])
                    live[r].frames.append(t)
                    live[r].indices.append(det)
                    live[r].boxes.append(boxes[det])
                    matched.add(det)
        for det in cand:
            if int(det) not in matched:
                live.append(Track([t], [int(det)], [boxes[det]]))
    return stitch_tracks(done + live, params)


def stitch_tracks(tracks: Sequence[Track], params: TrackingParams = DEFAULT_PARAMS) -> list[Track]:
    """Join track fragments of one person (see `TrackingParams.stitch_dist`); returns tracks
    in order of first appearance."""
    tracks = list(tracks)
    pairs: list[tuple[float, int, int]] = []
    for i, a in enumerate(tracks):
        end = a.boxes[-1]
        h = max(end[3] - end[1], 1e-6)
        for j, b in enumerate(tracks):
            gap = b.first - a.last
            if i == j or not 0 < gap <= params.max_gap:
                continue
            start = b.boxes[0]
            dist = np.linalg.norm(0.5 * (start[:2] + start[2:]) - 0.5 * (end[:2] + end[2:])) / h
            log_ratio = abs(np.log(max(start[3] - start[1], 1e-6) / h))
            if dist <= params.stitch_dist + params.gap_growth * (gap - 1) and log_ratio <= np.log(params.max_size_ratio):
                pairs.append((dist + log_ratio, i, j))
    nxt: dict[int, int] = {}
    prev: dict[int, int] = {}
    for _, i, j in sorted(pairs):
        if i in nxt or j in prev:
            continue
        k = i  # refuse a join that would close a loop
        while k in prev:
            k = prev[k]
        if k == j:
            continue
        nxt[i], prev[j] = j, i
    out = []
    for i, tr in enumerate(tracks):
        if i in prev:
            continue
        joined = Track(list(tr.frames), list(tr.indices), list(tr.boxes))
        k = i
        while k in nxt:
            k = nxt[k]
            joined.frames += tracks[k].frames
            joined.indices += tracks[k].indices
            joined.boxes += tracks[k].boxes
        out.append(joined)
    return sorted(out, key=lambda tr: (tr.first, tr.indices[0]))


def rank_tracks(tracks: Sequence[Track]) -> list[Track]:
    """Tracks by decreasing `Track.score` (size x persistence); ties keep the earlier one."""
    return sorted(tracks, key=lambda tr: (-tr.score, tr.first))


def choose_track(tracks: Sequence[Track], person: int | None = None) -> Track | None:
    """The `person`-th track by rank (1 = largest and most persistent, the default); None when
    there are fewer tracks than that."""
    rank = 1 if person is None else int(person)
    if rank < 1:
        raise ValueError(f"person must be 1 or more, got {person}")
    ranked = rank_tracks(tracks)
    return ranked[rank - 1] if rank <= len(ranked) else None


# ---------------------------------------------------------------------------------------------
# Tiling wide frames for the person detector
# ---------------------------------------------------------------------------------------------

def tile_spans(width: int, height: int, min_overlap: float = 0.2, max_aspect: float = 1.5) -> list[tuple[int, int]]:
    """Column spans `[(x0, x1), ...]` of square tiles (side = height) covering a frame wider
    than `max_aspect` : 1, neighbours overlapping by at least `min_overlap` of the side (so a
    person narrower than the overlap is whole in some tile); `[(0, width)]` otherwise.
    1768 x 994 gives two tiles, 0-994 and 774-1768."""
    if width <= max_aspect * height:
        return [(0, int(width))]
    side = int(height)
    n = int(np.ceil((width - side) / (side * (1.0 - min_overlap)))) + 1
    starts = np.round(np.linspace(0, width - side, n)).astype(int)
    return [(int(x0), int(x0) + side) for x0 in starts]


def is_cut(box: np.ndarray, span: tuple[int, int], width: int) -> bool:
    """Whether a pose's box `(x0, y0, x1, y1)` px reaches (within 1 % of the tile side) an edge
    of its tile `span` that is not the frame's own edge: the person goes on outside the tile."""
    x0, x1 = span
    margin = 0.01 * (x1 - x0)
    return bool((x0 > 0 and box[0] < x0 + margin) or (x1 < width and box[2] > x1 - margin))


def merge_tile_poses(per_tile: Sequence[np.ndarray], spans: Sequence[tuple[int, int]], width: int,
                     same_person_iou: float = 0.3) -> np.ndarray:
    """One list of poses `(N, K, 3)` (frame px + confidence) from each tile's `(N_i, K, 3)`
    (see merge_tile_poses_by_tile)."""
    return merge_tile_poses_by_tile(per_tile, spans, width, same_person_iou)[0]


def merge_tile_poses_by_tile(per_tile: Sequence[np.ndarray], spans: Sequence[tuple[int, int]], width: int,
                             same_person_iou: float = 0.3,
                             preferred: Collection[int] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Poses `(N, K, 3)` kept from each tile's `(N_i, K, 3)`, and the tile each came from `(N,)`.

    A person in the overlap is seen by two tiles; a pose whose box overlaps (IoU above
    `same_person_iou`) a pose already kept from another tile is that person again and dropped.
    Poses are kept in order of preference: not cut by their tile's inner edge (a cut pose has
    its limbs guessed outside the tile), then from a `preferred` tile (the caller passes the
    tiles kept in the previous frame: each tile has its own smoothing filter, so a person handed
    back and forth between two tiles on alternate frames jitters), then by mean confidence.
    Poses within one tile are distinct people (the landmarker's own output) and never merged.
    """
    k = next((p.shape[1] for p in per_tile if p.ndim == 3), 0)
    items: list[tuple[bool, bool, float, int, np.ndarray, np.ndarray]] = []
    for tile, ((x0, x1), poses) in enumerate(zip(spans, per_tile, strict=True)):
        if len(poses) == 0:
            continue
        boxes = boxes_from_points(poses)
        for pose, box in zip(poses, boxes):
            items.append((is_cut(box, (x0, x1), width), tile not in preferred, -float(np.mean(pose[:, 2])),
                          tile, pose, box))
    items.sort(key=lambda it: it[:4])
    kept: list[tuple[int, np.ndarray, np.ndarray]] = []
    for *_, tile, pose, box in items:
        if all(t == tile or box_iou(box[None], b[None])[0, 0] <= same_person_iou for t, _, b in kept):
            kept.append((tile, pose, box))
    if not kept:
        return np.zeros((0, k, 3)), np.zeros(0, dtype=int)
    return np.stack([pose for _, pose, _ in kept]), np.array([tile for tile, _, _ in kept], dtype=int)
