"""TileSchedule, the pure rule for which BlazePose tile runs on which frame, driven frame by
frame with hand-made answers (poses as boxes), so every decision is checked exactly."""

from __future__ import annotations

import numpy as np

from detectors.tile_schedule import TileSchedule

W = 1600
SPANS = [(0, 900), (700, W)]  # two tiles overlapping in x 700-900
LEFT = (100, 300)  # x ranges of people
ACROSS = (650, 950)  # cut by both tiles' inner edges
RIGHT = (1200, 1300)


def pose(x0: float, x1: float, conf: float = 0.9) -> np.ndarray:
    """A 4-keypoint pose `(4, 3)` spanning x0-x1, y 200-700."""
    return np.array([[x0, 200, conf], [x1, 200, conf], [x0, 700, conf], [x1, 700, conf]], float)


def schedule(spans=SPANS, phases=2, max_people=1, search_every=3, copy_search_every=5, lost_grace=4):
    return TileSchedule(spans, W, phases, max_people, search_every, copy_search_every, lost_grace)


def drive(sched: TileSchedule, n: int, sees) -> tuple[list[list[int]], list[int]]:
    """Run n frames; `sees(i, k)` lists the (x0, x1, conf) tile k finds on frame i. Returns the
    tiles that ran on each frame and the number of merged poses. (Answers come back at once:
    the schedule is exact either way.)"""
    ran, counts = [], []
    for i in range(n):
        tiles = [k for k in range(len(sched.spans)) if sched.runs(k, i)]
        ran.append(tiles)
        answers = {}
        for k in tiles:
            found = [pose(*p) for p in sees(i, k)]
            answers[k] = np.stack(found) if found else np.zeros((0, 4, 3))
        counts.append(len(sched.record(i, answers)))
    return ran, counts


def frames_of(ran, k):
    return [i for i, tiles in enumerate(ran) if k in tiles]


def test_the_best_view_tracks_and_an_empty_tile_is_searched_every_third_frame():
    ran, counts = drive(schedule(), 12, lambda i, k: [LEFT] if k == 0 else [])
    assert frames_of(ran, 0) == list(range(12)) and counts == [1] * 12
    # tile 1: the first two frames (its latest two answers count), then every 3rd frame
    assert frames_of(ran, 1) == [0, 1, 3, 6, 9]


def test_a_copy_of_someone_kept_from_another_tile_stops_tracking():
    # Both tiles see the person across them, cut; tile 1's copy is the more confident one.
    ran, counts = drive(schedule(), 12, lambda i, k: [(*ACROSS, 0.8 if k == 0 else 0.9)])
    assert counts == [1] * 12  # one person, not two
    assert frames_of(ran, 1) == list(range(12))
    # tile 0 holds only a copy, so its one-person landmarker could find nobody new there: it is
    # searched on every copy_search_every-th (5th) frame only
    assert frames_of(ran, 0) == [0, 1, 5, 10]


def test_someone_lost_is_looked_for_on_every_frame_where_they_were():
    # LEFT is tracked by tile 0 until frame 4; from frame 5 nobody sees them; they come back at 9.
    ran, counts = drive(schedule(lost_grace=6), 16, lambda i, k: [LEFT] if k == 0 and not 5 <= i < 9 else [])
    # tile 0: frames 0-6 (its latest two answers had them until frame 6), then every frame up
    # to 5 + 6 for the person lost on frame 5 (found again on 9), and tracking again from 9 on
    assert frames_of(ran, 0) == list(range(16))
    assert counts == [1] * 5 + [0] * 4 + [1] * 7
    # tile 1 does not hold LEFT's last position: it is only searched as an empty tile
    assert frames_of(ran, 1) == [0, 1, 3, 6, 9, 12, 15]


def test_the_lost_search_ends_after_the_grace_frames():
    ran, _ = drive(schedule(spans=[(0, W)], lost_grace=4), 20, lambda i, k: [LEFT] if i < 6 else [])
    # one tile: tracks 0-5, runs on 6 and 7 too (its latest two answers still had someone), then
    # 8-10 for the lost person (missed first on frame 6: up to frame 6 + 4), then every 3rd frame
    assert frames_of(ran, 0) == list(range(11)) + [12, 15, 18]


def test_a_lost_person_seen_again_by_another_tile_ends_the_search():
    # LEFT-ish person at x 750-850 (in both tiles) tracked by tile 0 until frame 3; tile 1 takes
    # them from frame 5 on. The search where they were lost stops once a pose covers that place.
    person = (750, 850)
    ran, _ = drive(schedule(lost_grace=10), 14,
                   lambda i, k: [person] if (k == 0 and i < 4) or (k == 1 and i >= 5) else [])
    # tile 1: empty-tile searches, then from frame 5 (the first decided after the loss on 4) on
    assert frames_of(ran, 1) == [0, 1, 3] + list(range(5, 14))
    # tile 0: tracking up to 5 (its latest two answers), then as an empty tile: the loss was
    # covered on frame 5
    assert frames_of(ran, 0) == [0, 1, 2, 3, 4, 5, 6, 9, 12]


def test_every_tile_tracks_its_own_person():
    ran, counts = drive(schedule(), 9, lambda i, k: [LEFT] if k == 0 else [RIGHT])
    assert ran == [[0, 1]] * 9 and counts == [2] * 9


def test_a_person_across_both_tiles_stays_with_one_tile_until_the_other_sees_them_whole():
    # Both copies cut, and which is more confident alternates every frame: the person stays with
    # the tile that had them (each tile smooths on its own; swapping every frame jitters). From
    # frame 8 the person fits inside tile 1 (uncut there): tile 1 takes over.
    def sees(i, k):
        if i >= 8:
            return [(760, 880, 0.7)] if k == 1 else [(760, 895, 0.9)]  # cut in tile 0 (edge 900)
        better = (i + k) % 2 == 0
        return [(*ACROSS, 0.95 if better else 0.8)]
    sched = schedule(copy_search_every=1)  # both tiles on every frame: every merge is a choice
    chosen = []
    original = sched.record

    def record(i, per_tile):
        poses = original(i, per_tile)
        chosen.append(sorted(sched._previous_tiles))
        return poses

    sched.record = record
    _, counts = drive(sched, 12, sees)
    assert counts == [1] * 12
    assert chosen == [[0]] * 8 + [[1]] * 4
