"""OpenPose JSON folders: reading hand-written files, person tracking, errors, write->read."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from detectors import layouts as L
from detectors import openpose_json as OJ
from model.keypoints import Keypoints2D
from model import skeleton as S
from model.errors import InputError

J = S.JOINT_INDEX
K, A, H = L.HIP_WIDTH_FACTOR, L.NECK_FROM_EARS, L.HEAD_FROM_FACE

# BODY_25 frontal figure, written out index by index (OpenPose order), px and confidence.
BODY25 = [
    (500, 100, 0.9),   # 0 Nose
    (500, 200, 0.8),   # 1 Neck
    (400, 200, 0.7),   # 2 RShoulder
    (380, 300, 0.6),   # 3 RElbow
    (370, 400, 0.5),   # 4 RWrist
    (600, 200, 0.65),  # 5 LShoulder
    (620, 300, 0.55),  # 6 LElbow
    (630, 400, 0.45),  # 7 LWrist
    (500, 500, 0.9),   # 8 MidHip
    (450, 500, 0.6),   # 9 RHip
    (452, 700, 0.61),  # 10 RKnee
    (454, 900, 0.62),  # 11 RAnkle
    (550, 500, 0.8),   # 12 LHip
    (548, 700, 0.81),  # 13 LKnee
    (546, 900, 0.82),  # 14 LAnkle
    (490, 90, 0.95),   # 15 REye
    (510, 90, 0.85),   # 16 LEye
    (480, 100, 0.4),   # 17 REar
    (520, 100, 0.3),   # 18 LEar
    (560, 930, 0.7), (570, 925, 0.7), (540, 915, 0.7),  # 19-21 left foot
    (440, 930, 0.7), (430, 925, 0.7), (460, 915, 0.7),  # 22-24 right foot
]
# The same figure in OpenPose COCO-18 order (no MidHip, no feet).
COCO18 = [BODY25[i] for i in (0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18)]

# Hand-computed 17 joints of BODY25 (see tests/test_layouts.py for the rules).
EXPECTED_BODY25 = {
    "root": (500, 500, 0.9), "right_hip": (500 - 50 * K, 500, 0.6), "left_hip": (500 + 50 * K, 500, 0.8),
    "right_knee": (452, 700, 0.61), "right_ankle": (454, 900, 0.62),
    "left_knee": (548, 700, 0.81), "left_ankle": (546, 900, 0.82),
    "spine": (500, 350, 0.8), "thorax": (500, 200, 0.8),
    "neck": (500, 200 - 100 * A, 0.3), "head": (500, 200 - 105 * H, 0.3),
    "left_shoulder": (600, 200, 0.65), "left_elbow": (620, 300, 0.55), "left_wrist": (630, 400, 0.45),
    "right_shoulder": (400, 200, 0.7), "right_elbow": (380, 300, 0.6), "right_wrist": (370, 400, 0.5),
}


def flat(points) -> list[float]:
    return [float(v) for p in points for v in p]


def shifted(points, dx=0.0, dy=0.0, scale=1.0):
    return [(x * scale + dx, y * scale + dy, c) for x, y, c in points]


def write_frame(d: Path, n: int, people: list[list[float]], stem: str = "clip") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    f = d / f"{stem}_{n:012d}_keypoints.json"
    f.write_text(json.dumps({"version": 1.3, "people": [
        {"person_id": [-1], "pose_keypoints_2d": kp} for kp in people]}))
    return f


def test_body25_file_by_hand(tmp_path):
    write_frame(tmp_path, 0, [flat(BODY25)])
    kp = OJ.read_openpose_dir(tmp_path, fps=25.0, image_size=(1000, 1000))
    assert kp.points.shape == (1, 17, 3) and kp.fps == 25.0 and kp.image_size == (1000, 1000)
    assert "body25" in kp.source
    for name, v in EXPECTED_BODY25.items():
        np.testing.assert_allclose(kp.points[0, J[name]], v, atol=1e-9, err_msg=name)


def test_coco18_file_by_hand(tmp_path):
    write_frame(tmp_path, 0, [flat(COCO18)])
    kp = OJ.read_openpose_dir(tmp_path, fps=30)
    p = kp.points[0]
    np.testing.assert_allclose(p[J["root"]], (500, 500, 0.6))      # mean of hips, min conf
    np.testing.assert_allclose(p[J["spine"]], (500, 350, 0.6))     # mean(root, thorax)
    np.testing.assert_allclose(p[J["thorax"]], (500, 200, 0.8))    # Neck keypoint
    np.testing.assert_allclose(p[J["left_hip"]], (500 + 50 * K, 500, 0.6))
    np.testing.assert_allclose(p[J["head"]], (500, 200 - 105 * H, 0.3))
    np.testing.assert_allclose(p[J["left_wrist"]], (630, 400, 0.45))


def test_body25b_only_when_named(tmp_path):
    # BODY_25B order: COCO-17, then UpperNeck, HeadTop, feet.
    coco17 = [BODY25[i] for i in (0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11)]
    write_frame(tmp_path, 0, [flat(coco17 + [(500, 150, 0.9), (500, 40, 0.9)] + BODY25[19:])])
    kp = OJ.read_openpose_dir(tmp_path, fps=30, layout="body25b")
    np.testing.assert_allclose(kp.points[0, J["thorax"]], (500, 200, 0.65))  # mid shoulders
    np.testing.assert_allclose(kp.points[0, J["left_elbow"]], (620, 300, 0.55))
    np.testing.assert_allclose(kp.points[0, J["root"]], (500, 500, 0.6))
    auto = OJ.read_openpose_dir(tmp_path, fps=30)  # 25 keypoints: read as BODY_25
    assert "body25 " in auto.source


def test_frame_order_and_gaps(tmp_path):
    # Unpadded numbers sort numerically; 7 is missing; numbering starts at 5.
    for n, dx in ((10, 50.0), (5, 0.0), (6, 10.0), (8, 30.0), (9, 40.0)):
        f = tmp_path / f"take2_{n}_keypoints.json"
        f.write_text(json.dumps({"people": [{"pose_keypoints_2d": flat(shifted(BODY25, dx))}]}))
    kp = OJ.read_openpose_dir(tmp_path, fps=30)
    assert kp.num_frames == 6
    np.testing.assert_allclose(kp.points[:, J["root"], 0], [500, 510, 0, 530, 540, 550])
    assert np.all(kp.points[2, :, 2] == 0) and kp.frames_missing() == 1


def test_frame_number(tmp_path):
    assert OJ.frame_number(Path("14_000000000030_keypoints.json")) == 30
    assert OJ.frame_number(Path("cam1_take3_rendered_0042_keypoints.json")) == 42
    assert OJ.frame_number(Path("video_keypoints.json")) is None


def test_multi_person_selection_and_tracking(tmp_path):
    big = BODY25
    small = shifted(BODY25, dx=900, scale=0.3)
    for n in range(12):
        people = [flat(shifted(big, dx=3 * n)), flat(shifted(small, dx=-2 * n))]
        if n % 2:
            people.reverse()  # list order changes; identity must follow proximity
        if n == 4:
            people = [flat(shifted(small, dx=-2 * n))]  # only the small one in frame 4
        write_frame(tmp_path, n, people)
    kp = OJ.read_openpose_dir(tmp_path, fps=30)
    root_x = kp.points[:, J["root"], 0]
    expect_big = 500 + 3 * np.arange(12)
    assert kp.points[4, :, 2].max() == 0  # the big person is absent in frame 4
    np.testing.assert_allclose(np.delete(root_x, 4), np.delete(expect_big, 4))
    kp1 = OJ.read_openpose_dir(tmp_path, fps=30, person=1)
    np.testing.assert_allclose(kp1.points[:, J["root"], 0], 900 + 0.3 * 500 - 2 * np.arange(12))
    with pytest.raises(InputError, match="only 2 people"):
        OJ.read_openpose_dir(tmp_path, fps=30, person=2)


def test_link_tracks_prefers_large_and_persistent():
    a = np.array(L.clean_points(np.array(BODY25, float)))
    far = a.copy()
    far[:, 0] += 2000
    brief_big = far.copy()
    brief_big[:, :2] *= 1.5
    # Person `a` in all 10 frames; a bigger person only in 2 frames.
    frames = [[a] + ([brief_big] if t < 2 else []) for t in range(10)]
    tracks = OJ.link_tracks(frames)
    assert len(tracks) == 2 and len(tracks[0].members) == 10 and len(tracks[1].members) == 2


def test_nan_and_negative_coordinates(tmp_path):
    kp = flat(BODY25)
    kp[3 * 3] = math.nan                     # RElbow x
    kp[3 * 6 + 2] = math.inf                 # LElbow confidence
    kp[3 * 4], kp[3 * 4 + 1] = -20.0, -5.0   # RWrist outside the image: kept
    f = write_frame(tmp_path, 0, [kp])
    write_frame(tmp_path, 1, [[math.nan] * 75])  # all-NaN person: an empty frame
    assert "NaN" in f.read_text()
    out = OJ.read_openpose_dir(tmp_path, fps=30)
    p = out.points
    assert p[0, J["right_elbow"], 2] == 0 and p[0, J["left_elbow"], 2] == 0
    np.testing.assert_allclose(p[0, J["right_wrist"]], (-20, -5, 0.5))
    assert out.num_frames == 2 and np.all(p[1, :, 2] == 0)


def test_image_size_inference():
    pts = np.array([[[589.0, 619.0, 0.9], [10.0, 3000.0, 0.0]]])  # the conf-0 point is ignored
    # 640x480, 854x480, 960x540, 1024x576 are too small; 1024x768 is the smallest-area fit.
    assert OJ.infer_image_size(pts) == (1024, 768)
    assert OJ.infer_image_size(np.array([[[300.0, 900.0, 1.0]]])) == (540, 960)  # portrait
    assert OJ.infer_image_size(np.array([[[5000.0, 100.0, 1.0]]])) == (5008, 112)


def test_inferred_size_contains_keypoints(tmp_path):
    write_frame(tmp_path, 0, [flat(BODY25)])
    kp = OJ.read_openpose_dir(tmp_path, fps=30)
    # Max x 630, max y 930 (foot points): portrait 540x960 is too narrow, so 768x1024.
    assert kp.image_size == (768, 1024) and "guessed" in kp.source


# ------------------------------------------------------------------------------- errors

def good_folder(d: Path, n: int = 3) -> None:
    for t in range(n):
        write_frame(d, t, [flat(BODY25)])


BAD_FILES = {
    "malformed": ('{\n "people": [\n  {"pose_keypoints_2d": [1, 2,, 3]}\n ]\n}', "malformed JSON", 3),
    "top_list": ("[]", "JSON object", None),
    "people_missing": ('{"version": 1.3}', "'people'", None),
    "people_not_list": ('{"people": {"a": 1}}', "'people'", None),
    "person_not_object": ('{"people": [3]}', "people\\[0\\]", None),
    "kp_missing": ('{"people": [{"face_keypoints_2d": []}]}', "pose_keypoints_2d", None),
    "kp_string": ('{"people": [{"pose_keypoints_2d": "1,2,3"}]}', "pose_keypoints_2d", None),
    "kp_text_value": ('{"people": [{"pose_keypoints_2d": [1, 2, "0.5"]}]}', "non-number", None),
    "kp_null": ('{"people": [{"pose_keypoints_2d": [1, null, 0.5]}]}', "non-number", None),
    "kp_bool": ('{"people": [{"pose_keypoints_2d": [1, 2, true]}]}', "non-number", None),
    "not_triplets": ('{"people": [{"pose_keypoints_2d": [1, 2, 0.5, 4]}]}', "multiple of 3", None),
    "unknown_count": ('{"people": [{"pose_keypoints_2d": %s}]}' % ([1.0] * 60), "no known layout", None),
    "other_layout": ('{"people": [{"pose_keypoints_2d": %s}]}' % flat(COCO18), "18 keypoints", None),
    "binary": (b"\xff\xfe\x00garbage", "cannot read", None),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_names_the_file(tmp_path, case):
    text, message, line = BAD_FILES[case]
    for t in range(1, 4):
        write_frame(tmp_path, t, [flat(BODY25)])
    # First file (a bad count decides nothing), except a layout change, which needs a layout.
    bad = tmp_path / ("clip_000000000004_keypoints.json" if case == "other_layout"
                      else "clip_000000000000_keypoints.json")
    if isinstance(text, bytes):
        bad.write_bytes(text)
    else:
        bad.write_text(text)
    with pytest.raises(InputError, match=message) as e:
        OJ.read_openpose_dir(tmp_path, fps=30)
    assert e.value.path == bad and bad.name in str(e.value)
    assert e.value.line == line


def test_folder_errors(tmp_path):
    with pytest.raises(InputError, match="not found") as e:
        OJ.read_openpose_dir(tmp_path / "nope", fps=30)
    assert e.value.path == tmp_path / "nope"
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no \\*_keypoints.json") as e:
        OJ.read_openpose_dir(tmp_path / "empty", fps=30)
    assert e.value.path == tmp_path / "empty"
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        OJ.read_openpose_dir(tmp_path / "file.txt", fps=30)


def test_name_and_numbering_errors(tmp_path):
    good_folder(tmp_path / "a")
    (tmp_path / "a" / "video_keypoints.json").write_text('{"people": []}')
    with pytest.raises(InputError, match="no frame number") as e:
        OJ.read_openpose_dir(tmp_path / "a", fps=30)
    assert e.value.path.name == "video_keypoints.json"
    good_folder(tmp_path / "b")
    write_frame(tmp_path / "b", 1, [flat(BODY25)], stem="other")
    with pytest.raises(InputError, match="frame number 1 also used"):
        OJ.read_openpose_dir(tmp_path / "b", fps=30)
    write_frame(tmp_path / "c", 0, [flat(BODY25)])
    write_frame(tmp_path / "c", 10**6, [flat(BODY25)])
    with pytest.raises(InputError, match="only 2 files"):
        OJ.read_openpose_dir(tmp_path / "c", fps=30)


def test_argument_errors(tmp_path):
    good_folder(tmp_path)
    for fps in (0, -30, math.nan):
        with pytest.raises(InputError, match="fps"):
            OJ.read_openpose_dir(tmp_path, fps=fps)
    for size in ((0, 480), (640,), "640x480", (math.inf, 480)):
        with pytest.raises(InputError, match="image_size"):
            OJ.read_openpose_dir(tmp_path, fps=30, image_size=size)
    with pytest.raises(InputError, match="unknown layout"):
        OJ.read_openpose_dir(tmp_path, fps=30, layout="openpose")
    with pytest.raises(InputError, match="25 keypoints per person"):
        OJ.read_openpose_dir(tmp_path, fps=30, layout="coco18")


def test_no_person_anywhere(tmp_path):
    for t in range(3):
        write_frame(tmp_path, t, [])
    write_frame(tmp_path, 3, [[0.0] * 75])  # all-zero confidences: no person either
    with pytest.raises(InputError, match="no person") as e:
        OJ.read_openpose_dir(tmp_path, fps=30)
    assert e.value.path == tmp_path


# ------------------------------------------------------------------------------- writing

def test_write_read_round_trip(tmp_path):
    src = tmp_path / "src"
    rng = np.random.default_rng(3)
    for t in range(20):
        if t == 7:
            write_frame(src, t, [])  # an empty frame
            continue
        pts = np.array(BODY25, float)
        pts[:, :2] += rng.normal(0, 15, (25, 2))
        pts[:, 2] = rng.uniform(0.1, 1.0, 25)
        pts[rng.integers(0, 25), 2] = 0.0  # one missing keypoint per frame
        write_frame(src, t, [flat(pts)])
    kp = OJ.read_openpose_dir(src, fps=30, image_size=(1280, 720))
    out = tmp_path / "out" / "clip"
    paths = OJ.write_openpose_dir(kp, out)
    assert [p.name for p in paths] == [f"clip_{t:012d}_keypoints.json" for t in range(20)]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["clip"]  # no temp folder left
    back = OJ.read_openpose_dir(out, fps=30, image_size=(1280, 720))
    np.testing.assert_allclose(back.points, kp.points, atol=1e-3)
    assert back.frames_missing() == kp.frames_missing() == 1
    doc = json.loads(paths[0].read_text())
    assert doc["version"] == 1.3 and len(doc["people"]) == 1
    person = doc["people"][0]
    assert person["person_id"] == [-1] and len(person["pose_keypoints_2d"]) == 75
    assert person["face_keypoints_2d"] == [] and "hand_left_keypoints_2d" in person
    assert json.loads(paths[7].read_text())["people"] == []
    # Slots with a direct source hold the 17-joint values: RKnee (10) = right_knee.
    np.testing.assert_allclose(person["pose_keypoints_2d"][30:33], kp.points[0, J["right_knee"]])


def test_write_into_existing_folder(tmp_path):
    kp = Keypoints2D(points=L.to_skeleton17(np.array([BODY25] * 3, float), "body25"), fps=30,
                     image_size=(1000, 1000))
    d = tmp_path / "kp"
    OJ.write_openpose_dir(kp, d, stem="x")
    OJ.write_openpose_dir(kp, d, stem="x")  # same files: overwritten in place
    assert len(list(d.iterdir())) == 3
    with pytest.raises(InputError, match="other \\*_keypoints.json") as e:
        OJ.write_openpose_dir(kp, d, stem="y")
    assert e.value.path == d


def test_motionet_example(shared_dir):
    kp = OJ.read_openpose_dir(shared_dir / "data/openpose/motionet_example_0", fps=30)
    assert kp.num_frames == 441 and kp.frames_missing() == 0
    p = kp.points
    ok = (p[:, J["head"], 2] > 0) & (p[:, J["right_ankle"], 2] > 0) & (p[:, J["left_ankle"], 2] > 0)
    head_above = p[:, J["head"], 1] < np.minimum(p[:, J["right_ankle"], 1], p[:, J["left_ankle"], 1])
    assert ok.mean() > 0.95 and head_above[ok].mean() > 0.95
    hips_above_knees = p[:, J["root"], 1] < np.minimum(p[:, J["right_knee"], 1], p[:, J["left_knee"], 1])
    assert hips_above_knees.mean() > 0.9
    xy = p[..., :2][p[..., 2] > 0]
    assert np.all(xy.max(axis=0) < kp.image_size)  # keypoints span ~590 x 620 px
