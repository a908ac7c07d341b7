"""Detection on every k-th frame (`--detect-fps`): stride choice, frame selection, interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from detectors import stride as ST


@pytest.mark.parametrize(("video_fps", "detect_fps", "k"), [
    (30.0, None, 1), (30.0, 30.0, 1), (30.5, 30.0, 1), (30.0, 15.0, 2), (29.97, 15.0, 2),
    (60.0, 30.0, 2), (60.0, 25.0, 3), (60.0, 20.0, 3), (30.0, 100.0, 1), (24.0, 8.0, 3),
])
def test_stride_detects_at_most_the_asked_rate(video_fps, detect_fps, k):
    assert ST.detection_stride(video_fps, detect_fps) == k
    if detect_fps is not None and k > 1:  # the smallest such stride
        assert video_fps / k <= 1.02 * detect_fps < video_fps / (k - 1)


def test_stride_rejects_a_non_positive_rate():
    with pytest.raises(ValueError):
        ST.detection_stride(30.0, 0.0)


def test_every_kth_yields_0_k_2k_and_counts_everything():
    frames = ST.EveryKth(iter(range(11)), 3)
    assert list(frames) == [0, 3, 6, 9]
    assert frames.total == 11


def test_interpolation_is_linear_between_detections_and_holds_at_the_end():
    # One joint moving x = 10 t, y = 100 - 2 t, detected at t = 0, 3, 6 (the clip has 8 frames).
    t = np.array([0, 3, 6])
    det = np.zeros((3, 1, 3))
    det[:, 0] = np.stack([10.0 * t, 100.0 - 2.0 * t, [0.9, 0.6, 0.3]], axis=-1)
    out = ST.interpolate_keypoints(det, 3, 8)
    assert out.shape == (8, 1, 3)
    np.testing.assert_allclose(out[:7, 0, 0], 10.0 * np.arange(7))
    np.testing.assert_allclose(out[:7, 0, 1], 100.0 - 2.0 * np.arange(7))
    np.testing.assert_allclose(out[:7, 0, 2], [0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3])
    np.testing.assert_allclose(out[7, 0], out[6, 0])  # after the last detection: held


def test_a_joint_missing_at_either_end_is_missing_between():
    det = np.zeros((3, 2, 3))
    det[:, 0] = [[0.0, 0.0, 1.0], [4.0, 4.0, 1.0], [8.0, 8.0, 1.0]]
    det[:, 1] = [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [9.0, 9.0, 1.0]]  # lost at the 2nd detection
    out = ST.interpolate_keypoints(det, 2, 6)
    np.testing.assert_allclose(out[:, 0, 0], [0, 2, 4, 6, 8, 8])
    # joint 1: present on frame 0 (detected), missing on 1-3 (a missing neighbour), back on 4-5
    assert list(out[:, 1, 2] > 0) == [True, False, False, False, True, True]
    assert np.all(out[1:4, 1] == 0.0)


def test_stride_1_is_the_identity():
    det = np.random.default_rng(0).random((7, 17, 3))
    np.testing.assert_array_equal(ST.interpolate_keypoints(det, 1, 7), det)


def test_frame_counts_that_do_not_match_are_refused():
    with pytest.raises(ValueError):
        ST.interpolate_keypoints(np.ones((3, 17, 3)), 2, 9)  # 3 detections cover 5-6 frames
    with pytest.raises(ValueError):
        ST.interpolate_keypoints(np.ones((3, 17, 3)), 2, 4)


def test_tracking_limits_are_kept_in_video_time():
    from detectors import tracking as tr

    base = tr.TrackingParams(max_gap=15, max_centre_dist=0.5, gap_growth=0.05)
    assert tr.params_for_stride(base, 1) == base
    two = tr.params_for_stride(base, 2)
    assert (two.max_gap, two.max_centre_dist, two.gap_growth) == (8, 1.0, 0.1)
    three = tr.params_for_stride(base, 3)
    assert (three.max_gap, three.max_centre_dist, three.gap_growth) == (5, 1.5, pytest.approx(0.15))
    assert (three.min_iou, three.max_size_ratio, three.stitch_dist) == (base.min_iou, base.max_size_ratio, base.stitch_dist)
