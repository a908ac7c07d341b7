"""Rendering: camera geometry against hand-computed projections and `model.camera`'s own
formula, drawn pixels where the projection says they are, contact sheets (tiles counted
from their separators), the video/GIF writers (read back with OpenCV / Pillow), the preview
(frame count, composite size, which input frame each preview frame shows) and the plots."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_cli_fakes import BONES, FakePredictor, fake_keypoints

from model.keypoints import Keypoints2D
from model import quaternion as Q
from model import skeleton as S
from model.camera import normalised_to_pixels
from model.motion import Motion
from model.postprocess import world
from motionet_cli.render import camera_view as CV
from motionet_cli.render import draw as D
from motionet_cli.render import plots, preview, scene, sheet, writers

cv2.setNumThreads(1)
P = D.PALETTE


def tpose_motion(T: int = 1, root=(0.0, 1.0, 0.0), contacts=(1.0, 0.0), fps: float = 30.0) -> Motion:
    """A T-pose (facing +Z, left = +X) standing still with the root at `root`."""
    rot = np.tile(Q.np_qidentity(()), (T, S.NUM_JOINTS, 1))
    return Motion(bones=BONES.copy(), rotations=rot, root_positions=np.tile(np.array(root, float), (T, 1)),
                  contacts=np.tile(np.array(contacts, float), (T, 1)), fps=fps)


def pixel(img: np.ndarray, xy) -> tuple[int, int, int]:
    x, y = (int(round(v)) for v in xy)
    return tuple(int(c) for c in img[y, x])


def side_colour(j: int) -> tuple[int, int, int]:
    name = S.JOINT_NAMES[j]
    return P.left if name.startswith("left") else P.right if name.startswith("right") else P.centre


# ------------------------------------------------------------------------------ geometry


def test_orbit_camera_projection_by_hand():
    # yaw 0, elevation 0: the camera stands at +Z of the target looking down -Z, so a point
    # (x, y, 0) lands at cx + f x / d, cy - f (y - ty) / d.
    cam = CV.orbit_camera(np.array([0.0, 1.0, 0.0]), 0.0, 0.0, 4.0, 500.0, (400, 300))
    np.testing.assert_allclose(cam.position, [0.0, 1.0, 4.0], atol=1e-12)
    xy, depth = cam.project(np.array([[0.5, 1.2, 0.0], [0.0, 1.0, -1.0]]))
    np.testing.assert_allclose(xy, [[200 + 500 * 0.5 / 4, 150 - 500 * 0.2 / 4], [200, 150]], atol=1e-9)
    np.testing.assert_allclose(depth, [4.0, 5.0], atol=1e-12)
    # yaw 90: camera at +X, looking down -X; world +Z is to the camera's right... no: its left.
    side = CV.orbit_camera(np.zeros(3), 90.0, 0.0, 2.0, 100.0, (100, 100))
    np.testing.assert_allclose(side.position, [2.0, 0.0, 0.0], atol=1e-12)
    (px, py), = side.project(np.array([[0.0, 0.0, 1.0]]))[0]
    assert px < 50 and abs(py - 50) < 1e-9  # +Z appears on the left when looking toward -X
    assert CV.yaw_of_camera(side) == pytest.approx(90.0)


def test_look_at_elevation_looks_down():
    cam = CV.orbit_camera(np.zeros(3), 0.0, 30.0, 2.0, 100.0, (100, 100))
    np.testing.assert_allclose(cam.position, [0.0, 1.0, math.sqrt(3.0)], atol=1e-12)
    np.testing.assert_allclose(cam.rotation @ cam.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(cam.rotation) == pytest.approx(1.0)  # a rotation, never a mirror
    np.testing.assert_allclose(cam.project(np.zeros((1, 3)))[0], [[50.0, 50.0]], atol=1e-9)


def test_video_camera_from_world_alignment_reprojects_like_the_network_camera():
    """After `to_world`, projecting the world motion through the recovered camera gives the
    same pixels as projecting the camera-frame motion with model.camera's formula."""
    kp = fake_keypoints(12, size=(640, 480))
    motion_cam = FakePredictor().predict(kp)
    # A tilted camera up (the floor fit falls back to it here) gives the alignment a real rotation.
    motion_w, align = world.to_world(motion_cam, camera_up=np.array([0.3, 1.0, 0.4]))
    assert not np.allclose(align.matrix(), np.eye(3))
    focal = 700.0
    cam = CV.camera_from_alignment(align.matrix(), align.translation, focal, kp.image_size)
    got, depth = cam.project(motion_w.positions())
    pc = motion_cam.positions()
    expected = normalised_to_pixels(pc[..., :2] / (-pc[..., 2:3]), kp.image_size, focal)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    np.testing.assert_allclose(depth, -pc[..., 2], atol=1e-9)


def test_clip_segments_cuts_at_the_near_plane():
    cam = CV.look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]), 100.0, (200, 200))  # identity camera
    a = np.array([[0.0, 0.0, -2.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    b = np.array([[1.0, 0.0, -2.0], [1.0, 0.0, -1.0], [0.0, 0.0, 2.0]])
    pa, pb, keep = CV.clip_segments(cam, a, b)
    np.testing.assert_array_equal(keep, [True, True, False])
    np.testing.assert_allclose(pa[0], [100, 100], atol=1e-9)
    np.testing.assert_allclose(pb[0], [150, 100], atol=1e-9)
    # Second segment: behind end (z = 1) is cut at depth NEAR_M, x stays 1 -> px = 100 + 100 / NEAR_M.
    np.testing.assert_allclose(pa[1], [100 + 100 / CV.NEAR_M, 100], atol=1e-6)
    np.testing.assert_allclose(pb[1], [200, 100], atol=1e-9)


def test_joint_side_from_names():
    left = ["left_knee", "LeftUpLeg", "LHipJoint", "lfemur", "mixamorig:LeftArm", "CC_Base_L_Thigh", "thigh.L", "LThumb"]
    right = ["right_hip", "RightHand", "RHipJoint", "rhumerus", "Bip01 R Calf", "hand_r"]
    centre = ["Hips", "root", "LowerBack", "Spine1", "Head", "lowerneck", "thorax", "HeadTop_End"]
    assert [D.joint_side(n) for n in left] == [1] * len(left)
    assert [D.joint_side(n) for n in right] == [-1] * len(right)
    assert [D.joint_side(n) for n in centre] == [0] * len(centre)


def test_grid_lines_are_world_anchored():
    a, b, axis = D.grid_segments(np.array([0.3, -0.2]), 1.0, 0.5, y=0.0)
    # x from floor(-0.7/0.5) = -2 to ceil(1.3/0.5) = 3 steps -> 6 lines; z from -3 to 2 -> 6 lines.
    np.testing.assert_allclose(a[:6, 0], [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(a[6:, 2], [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0])
    assert axis.sum() == 2 and np.all(a[:, 1] == 0.0) and np.all(b[:, 1] == 0.0)


# ------------------------------------------------------------------------------ pixels


def test_tpose_pixels_fall_where_the_projection_says():
    clip = scene.clip_from_motion(tpose_motion(root=(0.5, 1.0, -0.3), contacts=(1.0, 0.0)))
    size = (400, 400)
    cam = CV.orbit_camera(np.array([0.5, 1.0, -0.3]), 0.0, 0.0, 3.0, 480.0, size)
    img = scene.render_view(clip, 0, cam, grid=None)
    pos = clip.positions[0]
    # By hand: the camera is at (0.5, 1, 2.7); every joint is at depth 3 m, so 160 px per metre.
    xy = np.stack([200 + 160 * (pos[:, 0] - 0.5), 200 - 160 * (pos[:, 1] - 1.0)], axis=1)
    np.testing.assert_allclose(cam.project(pos)[0], xy, atol=1e-9)
    for j in range(S.NUM_JOINTS):
        assert pixel(img, xy[j]) == side_colour(j), S.JOINT_NAMES[j]
    # Facing the camera, the performer's left (+X, blue) is on the image's right.
    assert xy[S.JOINT_INDEX["left_wrist"], 0] > 200 > xy[S.JOINT_INDEX["right_wrist"], 0]
    # Right ankle planted: the contact disc shows beside the dot; left ankle lifted: no disc there.
    _, radius = scene.style_for(size)
    beside = np.array([0.5 * (radius + scene.contact_radius(radius)), 0.0])
    r_ankle, l_ankle = xy[S.FEET[0]], xy[S.FEET[1]]
    assert pixel(img, r_ankle + beside) == P.contact
    assert pixel(img, l_ankle + beside) == P.background
    # Far from the figure: background; the image is otherwise untouched.
    assert pixel(img, (5, 395)) == P.background
    assert pixel(img, (395, 5)) == P.background


def test_ground_grid_pixels():
    # Camera 1 m above the floor looking horizontally: the floor line x = 1 m at depth 2 m
    # passes through (cx + f * 1 / 2, cy + f * 1 / 2).
    cam = CV.orbit_camera(np.array([0.0, 1.0, 0.0]), 0.0, 0.0, 2.0, 100.0, (200, 200))
    img = D.canvas(cam.size)
    D.draw_ground_grid(img, cam, np.zeros(2), half_extent_m=2.0, step_m=1.0)
    near = img[148:153, 148:153].reshape(-1, 3).astype(int)
    assert np.min(np.abs(near - np.array(P.grid)).sum(axis=1)) <= 30
    assert pixel(img, (100, 40)) == P.background  # above the horizon: no floor
    assert pixel(img, (190, 60)) == P.background


def test_keypoints_drawn_at_their_pixels_and_missing_ones_skipped():
    kp = fake_keypoints(1, size=(640, 480)).points[0].copy()
    kp[S.JOINT_INDEX["left_wrist"], 2] = 0.0  # missing
    img = D.canvas((640, 480))
    D.draw_keypoints(img, kp, S.PARENTS, D.joint_colours(S.JOINT_NAMES), radius=3)
    for j in range(S.NUM_JOINTS):
        want = P.background if S.JOINT_NAMES[j] == "left_wrist" else side_colour(j)
        assert pixel(img, kp[j, :2]) == want, S.JOINT_NAMES[j]


# ------------------------------------------------------------------------------ sheets


def count_tiles(img: np.ndarray, separator) -> tuple[int, int, int]:
    """(rows, columns, non-empty cells) found from full separator-coloured rows and columns."""
    sep = np.all(img == np.array(separator, np.uint8), axis=2)

    def runs(mask: np.ndarray) -> list[tuple[int, int]]:
        out, start = [], None
        for i, m in enumerate(mask):
            if not m and start is None:
                start = i
            if m and start is not None:
                out.append((start, i))
                start = None
        if start is not None:
            out.append((start, len(mask)))
        return out

    rows, cols = runs(sep.all(axis=1)), runs(sep.all(axis=0))
    filled = sum(1 for r0, r1 in rows for c0, c1 in cols if not sep[r0:r1, c0:c1].all())
    return len(rows), len(cols), filled


@pytest.mark.parametrize("count, shape", [(12, (3, 4)), (5, (2, 3)), (1, (1, 1))])
def test_contact_sheet_has_the_tiles_asked_for(count, shape):
    clip = scene.clip_from_motion(FakePredictor().predict(fake_keypoints(40)))
    img = sheet.render_sheet(clip, count=count, tile_size=(64, 48))
    rows, cols = shape
    s = sheet.SEPARATOR_PX
    assert img.shape == (rows * 48 + (rows + 1) * s, cols * 64 + (cols + 1) * s, 3)
    assert count_tiles(img, P.separator) == (rows, cols, count)


def test_sheet_of_a_short_clip_has_one_tile_per_frame():
    clip = scene.clip_from_motion(tpose_motion(T=3))
    assert count_tiles(sheet.render_sheet(clip, count=12, tile_size=(40, 40)), P.separator)[2] == 3
    np.testing.assert_array_equal(scene.sample_frames(100, 5), [0, 25, 50, 74, 99])


def test_floor_height_snaps_to_zero_for_motionet_outputs():
    m, _ = world.to_world(FakePredictor().predict(fake_keypoints(20)))
    assert scene.floor_height(m.positions()) == 0.0
    pos = m.positions() + np.array([0.0, 1.5, 0.0])
    assert scene.floor_height(pos) == pytest.approx(np.percentile(pos[..., 1].min(axis=1), 5.0))


# ------------------------------------------------------------------------------ writers


def test_video_writer_frame_count_size_and_atomicity(tmp_path):
    frames = [np.full((48, 64, 3), 20 * i, np.uint8) for i in range(7)]
    out = tmp_path / "v.mp4"
    assert writers.write_video(out, iter(frames), 12.0, (64, 48)) == 7
    cap = cv2.VideoCapture(str(out))
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (64, 48)
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(12.0)
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f)
    assert len(got) == 7
    assert [round(float(f.mean()) / 20) for f in got] == list(range(7))  # the frames, in order
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]

    def failing():
        yield frames[0]
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        writers.write_video(tmp_path / "w.mp4", failing(), 12.0, (64, 48))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]  # nothing half-written
    with pytest.raises(ValueError):
        writers.write_video(tmp_path / "x.mp4", [np.zeros((10, 10, 3), np.uint8)], 12.0, (64, 48))


def test_gif_frames_and_timing(tmp_path):
    Image = pytest.importorskip("PIL.Image")  # Pillow comes with matplotlib (the test extras)

    assert writers.gif_step(120.0, 100) == 5 and writers.gif_step(30.0, 100) == 2 and writers.gif_step(25.0, 900) == 3
    frames = [D.draw_label(D.canvas((40, 30)), str(i), (2, 20)) for i in range(6)]
    frames[3][10:20, 10:20] = P.left
    out = tmp_path / "a.gif"
    assert writers.write_gif(out, frames, 20.0) == 6
    with Image.open(out) as im:
        assert (im.n_frames, im.size) == (6, (40, 30))
        assert im.info["duration"] == 50
        im.seek(3)
        rgb = np.asarray(im.convert("RGB"))
    assert tuple(int(c) for c in rgb[15, 15]) == tuple(reversed(P.left))  # exact palette colour
    assert tuple(int(c) for c in rgb[29, 39]) == tuple(reversed(P.background))


# ------------------------------------------------------------------------------ preview


def write_test_video(path: Path, frames: int, size=(320, 240), fps: float = 10.0) -> list[int]:
    """Frames of one flat grey each (value 20 + 20 i), so each preview frame's input panel tells
    which input frame it shows."""
    values = [20 + 20 * i for i in range(frames)]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for v in values:
        vw.write(np.full((size[1], size[0], 3), v, np.uint8))
    vw.release()
    return values


def read_all(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            return out
        out.append(f)


def test_preview_of_a_10_frame_video(tmp_path):
    video = tmp_path / "in.mp4"
    values = write_test_video(video, 10)
    kp = fake_keypoints(10, fps=10.0, size=(320, 240))
    motion, align = world.to_world(FakePredictor().predict(kp))
    out = tmp_path / "preview.mp4"
    stats = preview.render_pipeline_preview(out, motion, kp, align, 400.0, True, video=video)
    frames = read_all(out)
    # Input panel scaled to 480 px high: 640 x 480, twice (input, camera view), plus a 480 square.
    assert stats.size == (640 + 640 + 480, 480) and stats.frames == 10
    assert len(frames) == 10 and frames[0].shape == (480, 1760, 3)
    for f, v in zip(frames, values, strict=True):
        corner = f[300:340, 560:620].astype(float).mean()  # input-panel area away from the skeleton
        assert abs(corner - v) < 12
    # The keypoints are drawn on the input: the root keypoint (mid-image) is the midline colour.
    root_px = kp.points[0, 0, :2] * 2.0
    assert np.abs(frames[0][int(root_px[1]), int(root_px[0])].astype(int) - P.centre).max() < 40
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mp4", "preview.mp4"]


@pytest.mark.parametrize("lens_k1", [0.0, -0.1])
def test_preview_camera_panel_overlays_the_keypoints(lens_k1):
    """The camera-view panel shows the 3D skeleton where the video camera saw it: for a motion
    whose projection is exactly the keypoints, the joints land on the keypoint pixels. With a
    lens the scene's edges showed (`lens_k1`), the motion was read without it and the video
    shows it bent: the joints are drawn through the lens, onto the bent keypoints."""
    from model.lens_distortion import distort

    motion = tpose_motion(T=2, root=(0.6, 0.3, -4.0))  # toward a corner, where a lens bends most
    focal, size = 500.0, (400, 300)
    pos = motion.positions()
    pinhole = normalised_to_pixels(pos[..., :2] / (-pos[..., 2:3]), size, focal)
    xy = distort(pinhole, size, lens_k1)
    if lens_k1:
        moved = np.linalg.norm(xy[0] - pinhole[0], axis=-1)
        assert np.sum(moved > 3.0) >= 3 and moved.max() > 8.0  # the lens moves the head and an arm 3-10 px
    kp = Keypoints2D(points=np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1), fps=30.0, image_size=size)
    cam = CV.camera_from_alignment(np.eye(3), np.zeros(3), focal, size, lens_k1)
    r = preview.PreviewRenderer(scene.clip_from_motion(motion), kp, cam, floor=False)
    img = r.render(0)
    scale = 480 / 300
    panel_w = r.input_size[0]
    for j in range(S.NUM_JOINTS):
        if j in S.FEET:
            continue  # ankle dots sit inside contact discs; the centre is still the joint colour
        p_in = xy[0, j] * scale
        assert pixel(img, p_in) == side_colour(j), S.JOINT_NAMES[j]
        assert pixel(img, p_in + [panel_w, 0]) == side_colour(j), S.JOINT_NAMES[j]


def test_preview_without_video_streams_blank_panels(tmp_path):
    kp = fake_keypoints(4, size=(200, 100))
    motion, align = world.to_world(FakePredictor().predict(kp))
    out = tmp_path / "p.mp4"
    stats = preview.render_pipeline_preview(out, motion, kp, align, 300.0, True)
    assert stats.size == (960 + 960 + 480, 480) and stats.decode_s == 0.0
    frames = read_all(out)
    assert len(frames) == 4
    assert np.abs(frames[0][470, 10].astype(int) - P.background).max() < 12


# ------------------------------------------------------------------------------ plots


def test_rotation_speed_of_a_constant_spin():
    fps, rate = 30.0, 90.0  # deg/s about a tilted axis
    t = np.arange(10) / fps
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    half = np.radians(rate * t) / 2.0
    q = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    q[::2] *= -1.0  # q and -q are the same rotation
    speed = plots.rotation_speed_deg_s(q[:, None, :], fps)
    assert speed.shape == (9, 1)
    np.testing.assert_allclose(speed, rate, atol=1e-6)


def test_plots_are_written(tmp_path):
    pytest.importorskip("matplotlib")
    motion, _ = world.to_world(FakePredictor().predict(fake_keypoints(30)))
    paths = plots.write_plots(motion, tmp_path / "plots", title="clip")
    assert [p.name for p in paths] == list(plots.PLOT_NAMES)
    for p in paths:
        img = cv2.imread(str(p))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # drawn, not a blank page
    assert sorted(x.name for x in (tmp_path / "plots").iterdir()) == sorted(plots.PLOT_NAMES)


def test_preview_of_two_people_draws_each_in_their_own_colour():
    """Two people side by side in one world frame: in the input and camera-view panels every
    joint of each lands on its own pixel in that person's colour (`person_colours`: the side
    shading of person k's hue), and the side view frames them both."""
    focal, size = 500.0, (400, 300)
    people = [tpose_motion(T=2, root=(x, 0.0, -5.0)) for x in (-1.0, 1.0)]
    clips, kps = [], []
    for motion in people:
        pos = motion.positions()
        xy = normalised_to_pixels(pos[..., :2] / (-pos[..., 2:3]), size, focal)
        kps.append(Keypoints2D(points=np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1), fps=30.0,
                               image_size=size))
        clips.append(scene.clip_from_motion(motion))
    cam = CV.camera_from_alignment(np.eye(3), np.zeros(3), focal, size)
    r = preview.PreviewRenderer(clips, kps, cam, floor=False)
    img = r.render(0)
    scale = 480 / 300
    colours = [preview.person_colours(k, S.JOINT_NAMES) for k in range(2)]
    assert not np.array_equal(colours[0], colours[1])
    for k, kp in enumerate(kps):
        for j in (S.JOINT_INDEX["spine"], S.JOINT_INDEX["left_elbow"], S.JOINT_INDEX["right_knee"]):
            p_in = kp.points[0, j, :2] * scale
            assert pixel(img, p_in) == tuple(int(c) for c in colours[k][j]), (k, S.JOINT_NAMES[j])
            assert pixel(img, p_in + [r.input_size[0], 0]) == tuple(int(c) for c in colours[k][j]), (k, S.JOINT_NAMES[j])
    # Left lighter, right darker than the person's midline colour: the sides still read.
    spine, left, right = (colours[0][S.JOINT_INDEX[n]].astype(int) for n in ("spine", "left_elbow", "right_elbow"))
    assert left.sum() > spine.sum() > right.sum()
    # The side camera follows the pair: the group's centre, between the two roots.
    assert abs(r.framing.track[0][0]) < 0.05
    with pytest.raises(ValueError, match="keypoint sets"):
        preview.PreviewRenderer(clips, kps[:1], cam)


def test_preview_grid_stands_at_the_floor_under_the_person():
    """`floor_heights` (someone on a box, a floor at another level): each frame's grids, in the
    camera and the side view, lie at that frame's height; without it at Y = 0; without a floor
    none. `MotionReport.floor_heights` builds the heights from the report, in frames."""
    from dataclasses import replace

    from motionet_cli import pipeline as P

    motion = tpose_motion(T=4, root=(0.0, 0.3, -4.0))
    kp = fake_keypoints(4, size=(400, 300))
    cam = CV.camera_from_alignment(np.eye(3), np.zeros(3), 500.0, (400, 300))
    clip = scene.clip_from_motion(motion)
    heights = np.array([0.0, 0.0, -2.0, -2.0])
    r = preview.PreviewRenderer(clip, kp, cam, floor_heights=heights)
    for t, y in enumerate(heights):
        assert [g.y for g in r.grids(t)] == [y, y]
    assert [g.y for g in preview.PreviewRenderer(clip, kp, cam).grids(2)] == [0.0, 0.0]
    assert preview.PreviewRenderer(clip, kp, cam, floor=False, floor_heights=heights).grids(2) == (None, None)
    report = P.MotionReport(height_m=1.75, height_is_default=True, focal_px=800.0, focal_is_default=True,
                            rescaled=False, world_aligned=True, foot_ik=True)
    assert report.floor_heights(4, 30.0) is None
    stepped = replace(report, own_floor_m=0.5, floor_levels_s=((2 / 30, 4 / 30, -2.0),))
    np.testing.assert_allclose(stepped.floor_heights(4, 30.0), [0.5, 0.5, -1.5, -1.5])
