"""Choose, then follow (detectors.person_choice, detectors.person_follow): the person chosen is
the one the way before chose (every tile tracking everyone, the choice made at the end), and
their keypoints are where that way put them.

The way before still runs when BlazePoseDetector is given frames it can read only once (an
iterator), so each test computes its reference with it on the same clip.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from detectors import person_follow as pf
from detectors import stride as ST
from detectors.blazepose import BlazePoseDetector
from detectors.video import VideoFrames, open_video

from conftest import first_frames
from test_cli_video_real import write_video


# ------------------------------------------------------------------------- pure parts, no model


def test_guide_interpolates_between_sightings_and_reaches_one_stride():
    guide = pf.Guide(frames=np.array([0, 6, 30]), boxes=np.array([[0, 0, 10, 20], [60, 0, 70, 20], [0, 0, 10, 20]],
                                                                   dtype=float), reach=6)
    np.testing.assert_allclose(guide.box_at(3), [30, 0, 40, 20])  # halfway between 0 and 6
    assert guide.box_at(12) is not None and guide.box_at(12)[0] == 60  # nearest, within reach
    assert guide.box_at(18) is None  # 12 from 6 and 30: 24 apart is more than 2 reach
    assert guide.box_at(-6) is not None and guide.box_at(-7) is None


def test_same_person_gates_by_distance_in_box_heights_growing_with_the_gap():
    box = np.array([0.0, 0.0, 50.0, 100.0])
    assert pf.same_person(box + [90, 0, 90, 0], box)  # 0.9 heights away
    assert not pf.same_person(box + [150, 0, 150, 0], box)
    assert pf.same_person(box + [150, 0, 150, 0], box, gap=10)  # 1.5 <= 1.0 + 0.1 x 10


def test_video_frames_read_again_from_the_start_and_every_kth(tmp_path):
    frames = [np.full((32, 48, 3), 20 * i, np.uint8) for i in range(10)]
    video = VideoFrames(write_video(tmp_path / "ramp.mp4", frames))
    first = [int(f.mean()) for f in video]
    assert first == [int(f.mean()) for f in video] and len(first) == 10  # a second reading, the same
    every3 = [int(f.mean()) for f in video.every(3)]
    assert every3 == first[::3]
    assert [int(f.mean()) for f in ST.every_kth(ST.EveryKth(video, 2), 2)] == first[::4]
    assert ST.can_reread(video) and ST.can_reread([1, 2]) and ST.can_reread(ST.EveryKth(video, 2))
    assert not ST.can_reread(iter(video)) and not ST.can_reread(ST.EveryKth(iter([1, 2]), 2))


# ----------------------------------------------------------------------------- the Sports2D demo


def _compare(old, new) -> tuple[float, float, int]:
    """Median per-frame mean 2D distance (px) over frames both found, mean-keypoint distance (px)
    over those frames, and the frames found by one only."""
    fo, fn = np.any(old.confidence > 0, axis=1), np.any(new.confidence > 0, axis=1)
    both = (old.confidence > 0) & (new.confidence > 0)
    d = np.linalg.norm(old.xy - new.xy, axis=-1)
    per_frame = np.array([d[t][both[t]].mean() for t in range(len(d)) if both[t].any()])
    frames = fo & fn
    mean_old = old.xy[frames][both[frames]].mean(axis=0)
    mean_new = new.xy[frames][both[frames]].mean(axis=0)
    return float(np.median(per_frame)), float(np.linalg.norm(mean_old - mean_new)), int((fo ^ fn).sum())


@pytest.fixture(scope="module")
def demo(shared_dir, tmp_path_factory):
    """The first 120 frames of the Sports2D demo (the man on the box all along, the walking woman
    from frame 39), written to a clip of their own (mp4v)."""
    first = first_frames(shared_dir / "data" / "video" / "sports2d_demo.mp4", 120)
    return write_video(tmp_path_factory.mktemp("demo") / "demo120.mp4", first)


@pytest.mark.parametrize("person", [1, 2])
def test_choose_then_follow_keeps_the_person_and_their_keypoints(demo, person):
    info = open_video(demo)
    before = BlazePoseDetector(person=person)
    old = before.detect(iter(VideoFrames(demo)), info)  # read once: every tile tracks everyone
    now = BlazePoseDetector(person=person)
    progress: list[int] = []
    new = now.detect(VideoFrames(demo), info, progress=progress.append)  # choose, then follow
    median_px, mean_px, one_only = _compare(old, new)
    # measured on the Intel Xeon: person 1 (the man) 1.2 px per frame, means 0.2 px apart, no
    # frame found by one way only; person 2 (the woman, on a crop of her own) 4.3 px, 0.5 px, 6
    # frames (42 -> 37 for her first); the other person is hundreds of pixels away
    assert median_px < 8.0 and mean_px < 10.0, (median_px, mean_px)
    assert one_only <= 0.1 * info.frame_count, one_only
    assert now.last_choice.people >= 2 and now.last_choice.person == person
    assert now.last_choice.frames_found >= before.last_choice.frames_found - 6
    # the progress bar covers both readings of the clip: it rises to the clip's frames, never back
    assert progress == sorted(progress) and progress[-1] == info.frame_count


def test_of_two_people_the_larger_is_chosen_and_followed(shared_dir, tmp_path):
    """The demo's man alone (frames 0-38, columns 300-1293), beside a copy of himself at 0.7
    times the size: two people doing the same thing, the larger ranked first by both ways, and
    followed without the tracker moving to his smaller double."""
    first = first_frames(shared_dir / "data" / "video" / "sports2d_demo.mp4", 39)
    tiled = []
    for f in first:
        man = f[:, 300:1294]
        small = cv2.resize(man, None, fx=0.7, fy=0.7, interpolation=cv2.INTER_AREA)
        right = np.zeros_like(man[:, :small.shape[1]])
        right[-small.shape[0]:] = small
        tiled.append(np.ascontiguousarray(np.concatenate([man, right], axis=1)))
    clip = write_video(tmp_path / "two.mp4", tiled)
    info = open_video(clip)
    old = BlazePoseDetector().detect(iter(VideoFrames(clip)), info)
    det = BlazePoseDetector()
    new = det.detect(VideoFrames(clip), info)
    median_px, mean_px, one_only = _compare(old, new)
    assert det.last_choice.people == 2
    assert median_px < 8.0 and mean_px < 10.0 and one_only <= 3, (median_px, mean_px, one_only)
    xy = new.xy[new.confidence > 0.5]
    assert xy[:, 0].max() < 994, "every keypoint on the larger man, left of the seam"
    everyone = BlazePoseDetector().detect_all(VideoFrames(clip), info)
    assert len(everyone) == 2
    small_xy = everyone[1].xy[everyone[1].confidence > 0.5]
    assert small_xy[:, 0].min() > 994, "the second person followed is the smaller double"


def test_nobody_in_frames_read_twice_is_an_input_error_naming_the_video(demo):
    info = open_video(demo)
    blank = [np.zeros((info.height, info.width, 3), np.uint8)] * 3
    with pytest.raises(Exception) as err:
        BlazePoseDetector().detect(blank, info)
    assert err.type.__name__ == "InputError" and err.value.path == demo and "no person" in str(err.value)
