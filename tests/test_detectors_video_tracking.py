"""Person tracking and choice (detectors.tracking) on synthetic box sequences."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from detectors import tracking as tr


def _box(cx: float, cy: float, h: float, aspect: float = 0.4) -> np.ndarray:
    w = h * aspect
    return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


def _frames(*people_per_frame: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    boxes = [np.array(p, dtype=float).reshape(-1, 4) for p in people_per_frame]
    return boxes, [np.full(len(b), 0.9) for b in boxes]


def _owner(tracks: list[tr.Track], frame: int, index: int) -> int:
    """Which track (position in `tracks`) holds detection `index` of `frame`."""
    hits = [k for k, t in enumerate(tracks) for f, i in zip(t.frames, t.indices) if (f, i) == (frame, index)]
    assert len(hits) == 1
    return hits[0]


def test_box_iou_hand_values():
    a = np.array([[0, 0, 2, 2]])
    b = np.array([[1, 1, 3, 3], [0, 0, 2, 2], [5, 5, 6, 6]])
    np.testing.assert_allclose(tr.box_iou(a, b), [[1 / 7, 1.0, 0.0]])


def test_boxes_from_points_ignores_low_confidence():
    pts = np.array([[[10, 20, 0.9], [30, 60, 0.8], [500, 500, 0.0]]])
    np.testing.assert_allclose(tr.boxes_from_points(pts), [[10, 20, 30, 60]])


def test_suppress_duplicates_keeps_the_best_of_each_person():
    boxes = np.array([_box(100, 100, 200), _box(104, 98, 196), _box(400, 100, 200)])
    kept = tr.suppress_duplicates(boxes, np.array([0.5, 0.9, 0.7]), 0.6)
    assert kept.tolist() == [1, 2]


def test_two_people_crossing_keep_their_identity():
    """A walks right, B walks left at the same height and size; they overlap almost fully
    mid-clip. Detection order is shuffled every frame so the index gives nothing away."""
    rng = np.random.default_rng(0)
    n = 40
    frames, truth = [], []
    for t in range(n):
        a, b = _box(100 + 10 * t, 300, 200), _box(490 - 10 * t, 300, 200)
        order = rng.permutation(2)
        frames.append([[a, b][k] for k in order])
        truth.append(int(np.flatnonzero(order == 0)[0]))  # index of A in this frame
    # during the crossing (t = 18..21) only one of the two is detected: the occluded one drops
    for t in (19, 20):
        frames[t] = [frames[t][truth[t]]]
        truth[t] = 0
    boxes, scores = _frames(*frames)
    tracks = tr.link_tracks(boxes, scores)
    assert len(tracks) == 2
    track_a = _owner(tracks, 0, truth[0])
    for t in range(n):
        assert _owner(tracks, t, truth[t]) == track_a, f"A lost at frame {t}"
    assert len(tracks[1 - track_a].frames) == n - 2  # B resumed after its 2-frame occlusion


def test_person_leaving_and_returning_within_the_gap_is_one_track():
    frames = [[_box(200 + 3 * t, 300, 180)] for t in range(30)]
    for t in range(12, 20):  # 8 frames unseen (< max_gap 15)
        frames[t] = []
    tracks = tr.link_tracks(*_frames(*frames))
    assert len(tracks) == 1 and len(tracks[0].frames) == 22
    assert tracks[0].index_at(30)[12:20].tolist() == [-1] * 8


def test_person_gone_longer_than_the_gap_is_a_new_track():
    frames = [[_box(200, 300, 180)] for _ in range(40)]
    for t in range(10, 30):  # 20 frames > max_gap
        frames[t] = []
    tracks = tr.link_tracks(*_frames(*frames))
    assert [(t.first, t.last) for t in tracks] == [(0, 9), (30, 39)]


def test_one_person_disappearing_does_not_hand_their_track_to_another():
    """A (tall, left) vanishes at frame 10; B (right, far away) stays. B's track never takes
    A's frames and A's track does not jump to B."""
    frames = [[_box(100, 300, 300), _box(700, 300, 150)] if t < 10 else [_box(700, 300, 150)]
              for t in range(30)]
    tracks = tr.link_tracks(*_frames(*frames))
    assert sorted((t.first, t.last, len(t.frames)) for t in tracks) == [(0, 9, 10), (0, 29, 30)]


def test_size_jump_is_not_the_same_person():
    frames = [[_box(300, 300, 320)] for _ in range(5)] + [[_box(300, 300, 80)] for _ in range(5)]
    tracks = tr.link_tracks(*_frames(*frames))
    assert len(tracks) == 2


def test_single_glitched_detection_does_not_derail_the_track():
    """Frame 10 has one wrong box (a partial pose, lower); at frame 11 both the glitch and the
    person are seen: the person's track continues on the person (median prediction)."""
    person = [_box(500 - 8 * t, 300, 200) for t in range(20)]
    frames = [[b] for b in person]
    frames[10] = [_box(500 - 80, 370, 130)]
    frames[11] = [_box(500 - 88, 372, 132), person[11]]
    tracks = tr.link_tracks(*_frames(*frames))
    main = max(tracks, key=lambda t: len(t.frames))
    assert main.first == 0 and main.last == 19
    assert (11, 1) in zip(main.frames, main.indices)


def test_ranking_prefers_large_and_persistent_and_person_n_picks_by_rank():
    """Tall A seen 20 frames (score 20 x 300), small B seen 60 frames (60 x 80), medium C seen
    40 frames (40 x 200): ranking by pixel-frames is C (8000), A (6000), B (4800)."""
    frames = []
    for t in range(60):
        people = [_box(900, 500, 80)]
        if t < 20:
            people.append(_box(100, 300, 300))
        if 10 <= t < 50:
            people.append(_box(500, 300, 200))
        frames.append(people)
    tracks = tr.link_tracks(*_frames(*frames))
    ranked = tr.rank_tracks(tracks)
    assert [round(t.score) for t in ranked] == [8000, 6000, 4800]
    assert tr.choose_track(tracks) is ranked[0]
    assert tr.choose_track(tracks, 1) is ranked[0]
    assert tr.choose_track(tracks, 3) is ranked[2]
    assert tr.choose_track(tracks, 4) is None
    with pytest.raises(ValueError):
        tr.choose_track(tracks, 0)


def test_empty_and_degenerate_frames():
    boxes, scores = _frames([], [], [])
    assert tr.link_tracks(boxes, scores) == []
    bad = [np.array([[np.nan, 0, 10, 10], [5, 5, 5, 20]])]  # NaN and zero-width boxes dropped
    assert tr.link_tracks(bad, [np.array([0.9, 0.9])]) == []
    assert tr.choose_track([]) is None


def test_fragments_of_a_fast_move_are_stitched():
    """A flip: the centre jumps a full body height in the 2 frames the person is unseen, too
    far for the frame-to-frame gate but abutting the previous fragment: stitched into one."""
    frames = [[_box(300 + 5 * t, 300, 150)] for t in range(10)]
    frames += [[]]
    frames += [[_box(345 + 150 + 5 * t, 300, 150)] for t in range(10)]
    boxes, scores = _frames(*frames)
    assert len(tr.link_tracks(boxes, scores, tr.TrackingParams(stitch_dist=0.0))) == 2
    tracks = tr.link_tracks(boxes, scores)
    assert len(tracks) == 1 and tracks[0].frames == list(range(10)) + list(range(11, 21))


def test_stitching_needs_no_overlap_in_time_and_a_near_start():
    a = tr.Track(list(range(10)), [0] * 10, [_box(100, 300, 200)] * 10)
    far = tr.Track(list(range(12, 20)), [0] * 8, [_box(100 + 3 * 200, 300, 200)] * 8)  # 3 heights away
    overlap = tr.Track(list(range(8, 20)), [1] * 12, [_box(150, 300, 200)] * 12)  # starts before a ends
    late = tr.Track(list(range(40, 50)), [0] * 10, [_box(100, 300, 200)] * 10)  # 30 frames > max_gap
    near = tr.Track(list(range(12, 20)), [1] * 8, [_box(180, 300, 200)] * 8)
    assert len(tr.stitch_tracks([a, far, overlap, late])) == 4
    joined = tr.stitch_tracks([a, far, near])
    assert sorted(len(t.frames) for t in joined) == [8, 18]


def test_tile_spans():
    assert tr.tile_spans(1768, 994) == [(0, 994), (774, 1768)]
    assert tr.tile_spans(640, 480) == [(0, 640)]  # 4:3 is not split
    assert tr.tile_spans(1080, 1920) == [(0, 1080)]  # portrait is not split
    spans = tr.tile_spans(2560, 1080)
    assert len(spans) == 3 and spans[0][0] == 0 and spans[-1][1] == 2560
    assert all(b[0] <= a[1] - 0.2 * 1080 for a, b in itertools.pairwise(spans))  # overlap >= 20 %
    assert all(x1 - x0 == 1080 for x0, x1 in spans)


def _pose(box: np.ndarray, conf: float = 0.9) -> np.ndarray:
    """4-keypoint pose spanning `box` (corners)."""
    x0, y0, x1, y1 = box
    return np.array([[x0, y0, conf], [x1, y0, conf], [x0, y1, conf], [x1, y1, conf]])


def test_merge_tile_poses_keeps_the_uncut_view_of_a_person_in_the_overlap():
    spans = [(0, 994), (774, 1768)]
    whole = _pose(np.array([800, 100, 950, 500]), 0.7)  # inside tile 0, away from its cut at 994
    cut = _pose(np.array([770, 110, 950, 500]), 0.95)  # tile 1's view, past its cut at 774
    other = _pose(np.array([1300, 100, 1450, 500]))  # only tile 1
    close = _pose(np.array([830, 120, 980, 520]), 0.6)  # a second person in tile 0, overlapping
    merged = tr.merge_tile_poses([np.stack([whole, close]), np.stack([cut, other])], spans, 1768)
    has = lambda pose: any(np.array_equal(m, pose) for m in merged)
    assert len(merged) == 3
    assert has(whole) and not has(cut)  # the uncut view wins over the higher-scored cut one
    assert has(other) and has(close)
    assert tr.merge_tile_poses([np.zeros((0, 4, 3)), np.zeros((0, 4, 3))], spans, 1768).shape == (0, 4, 3)


def test_merge_says_which_tile_each_pose_came_from():
    spans = [(0, 994), (774, 1768)]
    whole = _pose(np.array([300, 100, 500, 500]), 0.6)
    cut = _pose(np.array([770, 100, 960, 500]), 0.95)  # tile 1's cut view of a person ...
    inside = _pose(np.array([780, 105, 960, 505]), 0.7)  # ... whom tile 0 sees whole
    poses, tiles = tr.merge_tile_poses_by_tile([np.stack([whole, inside]), cut[None]], spans, 1768)
    assert tiles.tolist() == [0, 0]  # tile 1's copy is dropped
    assert np.array_equal(poses[0], inside) and np.array_equal(poses[1], whole)  # more confident first
    poses, tiles = tr.merge_tile_poses_by_tile([np.zeros((0, 4, 3))] * 2, spans, 1768)
    assert poses.shape == (0, 4, 3) and tiles.shape == (0,)


def test_merge_keeps_a_person_with_the_preferred_tile_unless_only_that_view_is_cut():
    spans = [(0, 994), (774, 1768)]
    left = _pose(np.array([700, 100, 990, 500]), 0.6)  # cut by tile 0's edge at 994
    right = _pose(np.array([776, 100, 990, 500]), 0.9)  # cut by tile 1's edge at 774
    poses, tiles = tr.merge_tile_poses_by_tile([left[None], right[None]], spans, 1768, preferred={0})
    assert tiles.tolist() == [0]  # both cut: the preferred tile, though less confident
    whole = _pose(np.array([800, 100, 960, 500]), 0.5)  # uncut in tile 1
    poses, tiles = tr.merge_tile_poses_by_tile([left[None], whole[None]], spans, 1768, preferred={0})
    assert tiles.tolist() == [1] and np.array_equal(poses[0], whole)


def test_is_cut_only_at_a_tile_edge_inside_the_frame():
    assert tr.is_cut(np.array([770, 0, 900, 10]), (774, 1768), 1768)  # past tile 1's left edge
    assert not tr.is_cut(np.array([0, 0, 100, 10]), (0, 994), 1768)  # the frame's own edge
    assert tr.is_cut(np.array([800, 0, 990, 10]), (0, 994), 1768)  # within 1 % of 994
    assert not tr.is_cut(np.array([800, 0, 980, 10]), (0, 994), 1768)
