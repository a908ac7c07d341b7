"""BlazePose on a few real frames of the shared Sports2D clip (two people in view).

Reference boxes were read by eye off frame 100 with a 100 px grid drawn on it (not from any
detector): the man standing on the box spans x 590-700, y 80-450; the walking woman x 910-1150,
y 520-920. Boxes below add a margin of ~30-50 px.
"""

from __future__ import annotations


import numpy as np
import pytest

from detectors.blazepose import BlazePoseDetector, TasksPoseSource, _tasks_bundle
from detectors.video import open_video
from model import skeleton as S
from model.errors import InputError

from conftest import first_frames

MAN = np.array([550, 40, 740, 490])
WOMAN = np.array([870, 480, 1190, 960])
FIRST, COUNT = 98, 5
J = S.JOINT_INDEX


@pytest.fixture(scope="module")
def clip(shared_dir):
    """The video, its info, and its frames FIRST .. FIRST + COUNT - 1 (decoded once)."""
    video = shared_dir / "data" / "video" / "sports2d_demo.mp4"
    return video, open_video(video), first_frames(video, COUNT, FIRST)


def _inside(xy: np.ndarray, box: np.ndarray) -> bool:
    return bool(np.all((xy >= box[:2]) & (xy <= box[2:])))


@pytest.fixture(scope="module")
def both(clip):
    """Keypoints of person 1 and person 2 over frames 98-102, and the detectors."""
    _, info, frames = clip
    out = []
    for person in (1, 2):
        det = BlazePoseDetector(person=person)
        out.append((det.detect(iter(frames), info), det))
    return out


def test_keypoints_land_on_the_two_people(both):
    boxes = []
    for kp, det in both:
        assert kp.points.shape == (COUNT, 17, 3) and kp.image_size == (1768, 994) and kp.fps == 30.0
        # starting mid-clip, the detector may need a frame to pick someone up
        assert det.last_choice.frames_found >= COUNT - 1 and det.last_choice.people == 2
        assert kp.frames_missing() == COUNT - det.last_choice.frames_found
        sure = kp.confidence > 0.5
        assert sure[kp.confidence.max(axis=1) > 0].mean() > 0.6  # side views hide a few joints
        xy = kp.xy[sure]
        box = MAN if _inside(xy, MAN) else WOMAN
        assert _inside(xy, box), "every confident joint on one of the two people"
        boxes.append(tuple(box))
    assert boxes[0] != boxes[1], "person 1 and person 2 are different people"
    assert both[0][1].last_choice.scores[0] >= both[0][1].last_choice.scores[1]


def test_upright_people_have_joints_in_vertical_order(both):
    for kp, det in both:
        found = kp.confidence.max(axis=1) > 0
        y = kp.xy[found, :, 1]  # (T found, 17), y down
        for upper, lower in (("head", "neck"), ("neck", "thorax"), ("thorax", "root")):
            assert np.all(y[:, J[upper]] < y[:, J[lower]]), (upper, lower)
        for side in ("left", "right"):
            assert np.all(y[:, J[f"{side}_shoulder"]] < y[:, J[f"{side}_hip"]])
            assert np.all(y[:, J[f"{side}_hip"]] < y[:, J[f"{side}_knee"]])
            assert np.all(y[:, J[f"{side}_knee"]] < y[:, J[f"{side}_ankle"]])
        raw = det.last_landmarks  # BlazePose order: 11/12 shoulders, 23/24 hips, 27/28 ankles
        assert raw.shape == (COUNT, 33, 3)
        raw = raw[found]
        assert np.all(raw[:, [11, 12], 1].max(axis=1) < raw[:, [23, 24], 1].min(axis=1))
        assert np.all(raw[:, [23, 24], 1].max(axis=1) < raw[:, [27, 28], 1].min(axis=1))


def test_asking_for_a_third_person_is_an_input_error(clip):
    video, info, frames = clip
    with pytest.raises(InputError) as err:
        BlazePoseDetector(person=3).detect(frames[:2], info)
    assert err.value.path == video and "only 2 people" in str(err.value)


def test_no_person_is_an_input_error_after_reporting_progress(clip):
    video, info, _ = clip
    blank = (np.zeros((994, 1768, 3), np.uint8) for _ in range(3))
    calls = []
    with pytest.raises(InputError) as err:
        BlazePoseDetector().detect(blank, info, progress=calls.append)
    assert err.value.path == video and "no person" in str(err.value)
    assert calls == [1, 2, 3]


def test_legacy_single_person_fallback(clip, monkeypatch):
    """If the Tasks bundle cannot be built, the legacy solution is used and still tracked."""
    import detectors.blazepose as bp

    def broken(*args, **kwargs):
        raise RuntimeError("no bundle")

    monkeypatch.setattr(bp, "TasksPoseSource", broken)
    source = bp.make_pose_source()
    assert isinstance(source, bp.LegacyPoseSource)
    _, info, frames = clip
    try:
        points, _, choice = bp.follow_person(frames, info, source)
    finally:
        source.close()
    assert choice.people >= 1 and choice.frames_found >= COUNT - 1
    sure = points[..., 2] > 0.5
    xy = points[..., :2][sure]
    assert _inside(xy, MAN) or _inside(xy, WOMAN)


def test_tasks_bundle_is_built_from_the_wheel(shared_dir):
    """The .task bundle is a stored zip of the two models, made offline from the wheel."""
    import io
    import zipfile

    with zipfile.ZipFile(io.BytesIO(_tasks_bundle())) as z:
        assert sorted(z.namelist()) == ["pose_detector.tflite", "pose_landmarks_detector.tflite"]
        assert all(i.compress_type == zipfile.ZIP_STORED for i in z.infolist())
    TasksPoseSource().close()  # the Tasks API accepts it


def test_a_person_across_both_tiles_is_tracked_by_one_tile_at_a_time(shared_dir, monkeypatch):
    """The man moved to the middle of the frame (frames 0-38 shifted 241 px right), across both
    image tiles (x 0-994 and 774-1768): one track, and about one tile run per frame (before
    detectors/tile_schedule.py both tiles tracked him on every frame: 78 runs for 39 frames)."""
    video = shared_dir / "data" / "video" / "sports2d_demo.mp4"
    first = first_frames(video, 39)
    shift = 241
    moved = [np.concatenate([np.zeros_like(f[:, :shift]), f[:, :-shift]], axis=1) for f in first]
    runs = []
    original = TasksPoseSource._detect_tile

    def counted(self, k, phase, rgb, timestamp_ms):
        runs.append(k)
        return original(self, k, phase, rgb, timestamp_ms)

    monkeypatch.setattr(TasksPoseSource, "_detect_tile", counted)
    det = BlazePoseDetector()
    kp = det.detect(iter(moved), open_video(video))
    assert det.last_choice.people == 1 and det.last_choice.frames_found == len(moved)
    assert len(runs) <= 1.4 * len(moved), len(runs)  # measured: 48 (22 + 26, handed over)
    xy = kp.xy[kp.confidence > 0.5]
    assert _inside(xy, MAN + np.array([shift - 100, 0, shift + 100, 0]))  # the man, moved (he moves ~60 px)
