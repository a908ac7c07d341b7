"""How TasksPoseSource spreads frames over its landmarkers (phases, tiles, empty-tile search),
with fake landmarkers: each finds a "person" where the frame has a bright rectangle, and logs
which frames it saw, so the schedule is checked exactly and without the models' runtime."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import ndimage

from detectors import tracking as tr

W, H = 1600, 900  # two tiles: x 0-900 and 700-1600
LEFT = (100, 200, 300, 700)  # person boxes x0, y0, x1, y1 (frame px)
RIGHT = (1200, 200, 1400, 700)


class FakeLandmarker:
    """Finds a pose spanning each bright rectangle of its input (largest first, at most
    `num_poses`); logs the frame timestamps it saw."""

    active = 0
    most_active = 0
    lock = threading.Lock()

    def __init__(self, log: list, num_poses: int):
        self.seen: list[int] = []
        self.num_poses = num_poses
        log.append(self)

    def detect_for_video(self, image, timestamp_ms: int):
        with FakeLandmarker.lock:
            FakeLandmarker.active += 1
            FakeLandmarker.most_active = max(FakeLandmarker.most_active, FakeLandmarker.active)
        assert not self.seen or timestamp_ms > self.seen[-1], "frames out of order for one landmarker"
        self.seen.append(timestamp_ms)
        time.sleep(0.003)  # long enough for the other landmarkers' work to overlap
        pixels = image.numpy_view()
        h, w = pixels.shape[:2]
        labels, n = ndimage.label(pixels[..., 0] > 128)
        poses = []
        for rows, cols in ndimage.find_objects(labels):
            u = np.linspace(cols.start, cols.stop - 1, 33) / w
            v = np.linspace(rows.start, rows.stop - 1, 33) / h
            poses.append((rows.stop - rows.start, [SimpleNamespace(x=a, y=b, visibility=0.9) for a, b in zip(u, v)]))
        poses.sort(key=lambda p: -p[0])
        with FakeLandmarker.lock:
            FakeLandmarker.active -= 1
        return SimpleNamespace(pose_landmarks=[p for _, p in poses[:self.num_poses]])

    def close(self):
        pass


@pytest.fixture
def make_source(monkeypatch):
    """TasksPoseSource factory whose landmarkers are FakeLandmarkers (in creation order: tile 0
    phase 0, tile 0 phase 1, ..., then tile 1)."""
    from mediapipe.tasks.python import vision

    from detectors.blazepose import TasksPoseSource

    made: list[FakeLandmarker] = []
    monkeypatch.setattr(vision.PoseLandmarker, "create_from_options",
                        staticmethod(lambda options: FakeLandmarker(made, options.num_poses)))
    FakeLandmarker.most_active = 0

    def make(**kwargs):
        made.clear()
        return TasksPoseSource(quiet=False, **kwargs), made

    return make


def frame(*boxes) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    for x0, y0, x1, y1 in boxes:
        img[y0:y1, x0:x1] = 255
    return img


def timestamps(n: int) -> list[int]:
    return [33 * i + 1 for i in range(n)]


def frames_seen(landmarker: FakeLandmarker, n: int) -> list[int]:
    index = {ms: i for i, ms in enumerate(timestamps(n))}
    return [index[ms] for ms in landmarker.seen]


def run(source, frames) -> list[np.ndarray]:
    try:
        return list(source.stream(zip(frames, timestamps(len(frames)))))
    finally:
        source.close()


def test_frames_alternate_between_phases_and_answers_keep_frame_order(make_source):
    source, made = make_source(phases=2, search_every=3)
    n = 12
    out = run(source, [frame(LEFT) for _ in range(n)])
    assert tr.tile_spans(W, H) == [(0, 900), (700, 1600)] and len(made) == 4
    assert len(out) == n
    for poses in out:  # one person, where the rectangle is, every frame
        assert poses.shape == (1, 33, 3)
        np.testing.assert_allclose(poses[0, [0, -1], :2], [[100, 200], [299, 699]], atol=1.0)
    left_even, left_odd, right_even, right_odd = made
    assert frames_seen(left_even, n) == list(range(0, n, 2))  # the busy tile: every frame, in turns
    assert frames_seen(left_odd, n) == list(range(1, n, 2))
    # The empty tile: searched on its first frames (until two answers without anyone, the
    # second frame handed out before the first answer came back), then only on every 3rd.
    right = sorted(frames_seen(right_even, n) + frames_seen(right_odd, n))
    assert right == [0, 1, 2] + list(range(3, n, 3)), right
    assert 1 < FakeLandmarker.most_active <= 4  # frames really were worked on at once


def test_someone_entering_an_empty_tile_is_found_on_its_next_search_frame(make_source):
    source, made = make_source(phases=2, search_every=3)
    n, enters = 15, 7
    out = run(source, [frame(LEFT, RIGHT) if i >= enters else frame(LEFT) for i in range(n)])
    counts = [len(p) for p in out]
    assert counts[:enters] == [1] * enters
    assert counts[enters:9] == [1, 1]  # frame 9 is the first search frame from frame 7 on
    # Frame 10 was handed out before frame 9's answer came back (two frames in flight), so it
    # still searched on the old answers: a one-frame hole, then every frame.
    assert counts[9:] == [2, 1] + [2] * (n - 11)


def test_someone_across_the_tile_boundary_is_tracked_by_one_tile(make_source):
    across = (600, 200, 1000, 700)  # in neither tile whole (they overlap in x 700-900)
    source, made = make_source(phases=2, search_every=3)
    n = 12
    out = run(source, [frame(across) for _ in range(n)])
    assert [len(p) for p in out] == [1] * n  # one person, not two
    seen = [sorted(frames_seen(made[2 * k], n) + frames_seen(made[2 * k + 1], n)) for k in (0, 1)]
    # the two cut copies are equally confident: the first tile's is kept and tracks; the other
    # holds only a copy and is searched on every COPY_SEARCH_EVERY-th (10th) frame
    assert seen == [list(range(n)), [0, 1, 2, 10]], seen


def test_one_phase_and_search_every_frame_is_the_plain_schedule(make_source):
    source, made = make_source(phases=1, search_every=1)
    n = 6
    try:
        out = [source(frame(LEFT), ms) for ms in timestamps(n)]  # one frame at a time via __call__
    finally:
        source.close()
    assert len(made) == 2 and [len(p) for p in out] == [1] * n
    assert frames_seen(made[0], n) == frames_seen(made[1], n) == list(range(n))


def test_the_schedule_repeats_exactly(make_source):
    logs = []
    for _ in range(2):
        source, made = make_source(phases=2, search_every=3)
        n = 10
        frames = [frame(LEFT, RIGHT) if i % 4 else frame(LEFT) for i in range(n)]
        try:
            out = list(source.stream(zip(frames, timestamps(n))))
        finally:
            source.close()
        logs.append(([m.seen for m in made], [p.tolist() for p in out]))
    assert logs[0] == logs[1]


def test_a_frame_size_change_is_a_value_error_naming_the_frame(make_source):
    source, _ = make_source(phases=2)
    frames = [frame(LEFT), frame(LEFT), np.zeros((H, W - 10, 3), np.uint8)]
    try:
        with pytest.raises(ValueError, match="frame 2: frame size changed"):
            list(source.stream(zip(frames, timestamps(3))))
    finally:
        source.close()
