"""World up from the scene's vertical edges (`model.scene_lines`, `detectors.scene_lines`),
checked against scenes of known geometry (`model.synthetic_scene`): a camera of known pitch,
roll and focal length over posts, wall edges and clutter."""

from __future__ import annotations

import numpy as np
import pytest

from model import camera as C
from model import scene_lines as SL
from model.gravity import GravityEstimate, angle_deg, with_known_tilt, with_scene_vertical
from model.camera_tilt import CameraTilt
from model.synthetic_scene import SceneCamera, draw_scene, fixed_camera_frames, merge, scene_segments


def _clip(cam: SceneCamera, rng, frames: int = 8, same_scene: bool = True, **kw) -> SL.LineSegments:
    """Edges of `frames` frames: one scene seen again and again by a fixed camera (with fresh
    endpoint noise per frame), or with `same_scene=False` a new random scene in each."""
    if same_scene:
        return fixed_camera_frames(cam, rng, frames, **kw)
    return merge([scene_segments(cam, rng, frame=k, **kw) for k in range(frames)])


def test_plane_normals_contain_the_direction_of_a_projected_line():
    """A 3D line's image edge has a plane that contains the line's direction: hand-made case, a
    vertical line 2 m right and 5 m ahead of a level camera."""
    ends = np.array([[[2.0 / 5.0, -1.0 / 5.0], [2.0 / 5.0, 1.5 / 5.0]]])  # x = 2, y = -1 .. 1.5, depth 5
    n = SL.plane_normals(ends)[0]
    assert abs(n @ np.array([0.0, 1.0, 0.0])) < 1e-12
    # The plane also holds the camera-frame points themselves.
    for p in ([2.0, -1.0, -5.0], [2.0, 1.5, -5.0]):
        assert abs(n @ np.array(p)) < 1e-12


@pytest.mark.parametrize("pitch, roll", [(0.0, 0.0), (-15.0, 8.0), (20.0, -12.0), (45.0, 5.0), (60.0, -15.0)])
def test_up_recovered_from_a_fixed_camera(pitch, roll):
    """With the true focal length, up comes back within 0.3 degrees across the widened cameras'
    range (pitch -20..60, roll +-15), from a prior 8 degrees off in pitch and 4 in roll."""
    rng = np.random.default_rng(int(abs(pitch * 10 + roll)))
    cam = SceneCamera(pitch, roll, yaw_deg=37.0, height_m=1.6)
    prior = C.up_from_pitch_roll(pitch + 8.0, roll - 4.0)
    found = SL.scene_vertical(_clip(cam, rng), cam.focal_px, prior)
    assert found.found, found.why_not
    assert angle_deg(found.up, cam.up()) < 0.3
    assert abs(found.pitch_deg - pitch) < 0.3 and abs(found.roll_deg - roll) < 0.3
    assert found.frames_used == 8 and found.edges >= 8 * SL.MIN_SEGMENTS


def test_many_scenes_each_frame_new():
    """Harder than a fixed camera: a new random scene in every frame, so every frame must find
    its own verticals. Over 60 random cameras, 90 % answer and none is more than 1 degree off."""
    rng = np.random.default_rng(7)
    errors, answered = [], 0
    for _ in range(60):
        cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
        prior = C.up_from_pitch_roll(cam.pitch_deg + rng.normal(0, 8), cam.roll_deg + rng.normal(0, 4))
        found = SL.scene_vertical(_clip(cam, rng, same_scene=False), cam.focal_px, prior)
        if found.found:
            answered += 1
            errors.append(float(angle_deg(found.up, cam.up())))
    assert answered >= 54
    assert max(errors) < 1.0


def test_roll_does_not_need_the_focal_length_and_pitch_does():
    """Read with a focal length 0.63x or 1.25x the true one, the roll stays within 0.3 degrees,
    while tan(pitch) scales by the error (the reason pitch is only taken with --focal)."""
    rng = np.random.default_rng(11)
    cam = SceneCamera(35.0, 9.0, yaw_deg=10.0, height_m=2.5)
    segs = _clip(cam, rng)
    for scale in (1.0 / 0.63, 0.8):  # the assumed focal against the true one
        found = SL.scene_vertical(segs, cam.focal_px * scale, cam.up())
        assert found.found, found.why_not
        assert abs(found.roll_deg - 9.0) < 0.3
        expected = np.degrees(np.arctan(np.tan(np.radians(35.0)) * scale))
        assert abs(found.pitch_deg - expected) < 0.5


@pytest.mark.parametrize("kind", ["clutter", "horizontals"])
def test_no_verticals_gives_no_answer(kind):
    """Scenes with no vertical edge: random clutter (60 edges a frame), or only horizontal wall
    edges with clutter. Over 40 cameras not one answer is made up."""
    rng = np.random.default_rng(3 if kind == "clutter" else 4)
    for _ in range(40):
        cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
        kw = dict(verticals=0, horizontals=0, clutter=60) if kind == "clutter" else dict(verticals=0, horizontals=15, clutter=30)
        found = SL.scene_vertical(_clip(cam, rng, same_scene=False, **kw), cam.focal_px, cam.up())
        assert not found.found, (cam, found.summary())
        assert found.why_not


def test_a_moving_camera_is_refused():
    """Frames whose roll changes by 6 degrees over the clip disagree by more than the limit."""
    rng = np.random.default_rng(5)
    parts = [scene_segments(SceneCamera(10.0, roll, 20.0, 1.5), rng, frame=k)
             for k, roll in enumerate(np.linspace(-3.0, 3.0, 8))]
    found = SL.scene_vertical(merge(parts), 1469.0, C.up_from_pitch_roll(10.0, 0.0))
    assert not found.found and "disagree" in found.why_not
    assert found.spread_deg > SL.MAX_FRAME_SPREAD_DEG


def test_the_prior_decides_which_family_is_vertical():
    """A prior farther than the window from the true up finds nothing (the verticals are not
    candidates); the scene's horizontal edges never stand in for them."""
    rng = np.random.default_rng(9)
    cam = SceneCamera(10.0, 0.0, 0.0, 1.5)
    segs = _clip(cam, rng)
    assert SL.scene_vertical(segs, cam.focal_px, C.up_from_pitch_roll(10.0 + 25.0, 0.0)).found
    assert not SL.scene_vertical(segs, cam.focal_px, C.up_from_pitch_roll(10.0 + 45.0, 0.0)).found


def test_no_edges_and_too_few_frames():
    empty = SL.LineSegments(np.zeros((0, 2, 2)), np.zeros(0), (1280, 720), 8)
    assert SL.scene_vertical(empty, 1469.0, np.array([0.0, 1.0, 0.0])).why_not == "no straight edges found"
    rng = np.random.default_rng(2)
    cam = SceneCamera(5.0, 2.0)
    one = scene_segments(cam, rng)  # one frame of eight has edges
    found = SL.scene_vertical(SL.LineSegments(one.endpoints, one.frames, one.image_size, 8), cam.focal_px, cam.up())
    assert not found.found and "1 of 8 frames" in found.why_not


def test_answers_repeat():
    rng = np.random.default_rng(1)
    cam = SceneCamera(25.0, -6.0, 50.0, 2.0)
    segs = _clip(cam, rng, same_scene=False)
    a = SL.scene_vertical(segs, cam.focal_px, cam.up())
    b = SL.scene_vertical(segs, cam.focal_px, cam.up())
    assert a.found and np.array_equal(a.up, b.up)


def test_false_alarms_count():
    """Hand-computed: 10 candidates, tolerance 1 degree, a window of 90 degrees (every edge is a
    candidate, so the chance to point at a given vanishing point is 2 x 1 / 180), 4 inliers:
    C(10, 2) P[Bin(8, 1/90) >= 2]."""
    rng = np.random.default_rng(0)
    mids = rng.uniform(-0.3, 0.3, (10, 2))
    ends = np.stack([mids - 0.02, mids + 0.02], axis=1)
    up = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(SL.chance_in_plane(ends, up, np.full(10, 90.0)), 1.0)
    p = 1.0 / 90.0
    expected = 45 * (1 - (1 - p) ** 8 - 8 * p * (1 - p) ** 7)
    assert SL.false_alarms(ends, np.full(10, 1.0), up, 4, window_deg=90.0) == pytest.approx(expected)
    # More inliers are less likely by chance; a narrower window makes each candidate likelier.
    assert SL.false_alarms(ends, np.full(10, 1.0), up, 5, window_deg=90.0) < expected
    assert SL.false_alarms(ends, np.full(10, 1.0), up, 4, window_deg=30.0) > expected


def test_image_angle_and_distinct_lines():
    """An edge pointing at the vanishing point has angle 0; turned by 10 degrees, 10. A level
    camera's up has its vanishing point at infinity, straight up the image. The two sides of a
    3 px pole are one line, two poles are two."""
    up_far = np.array([0.0, 1.0, 0.0])
    vertical = np.array([[[0.2, -0.1], [0.2, 0.1]]])
    assert SL.image_angle_deg(vertical, up_far)[0] == pytest.approx(0.0, abs=1e-9)
    t = np.radians(10.0)
    turned = np.array([[[0.2 - 0.1 * np.sin(t), -0.1 * np.cos(t)], [0.2 + 0.1 * np.sin(t), 0.1 * np.cos(t)]]])
    assert SL.image_angle_deg(turned, up_far)[0] == pytest.approx(10.0)
    # A finite vanishing point at (0, -1): an edge on the line from (0.5, 0) toward it points at it.
    up_high = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)  # (x, y) / -z = (0, -1)
    toward = np.array([[[0.5, 0.0], [0.45, -0.1]]])
    assert SL.image_angle_deg(toward, up_high)[0] == pytest.approx(0.0, abs=1e-9)
    assert SL.image_angle_deg(toward, np.stack([up_far, up_high])).shape == (1, 2)
    f = 1469.0
    poles = np.array([[[0.2, -0.1], [0.2, 0.1]], [[0.2 + 3 / f, -0.1], [0.2 + 3 / f, 0.1]], [[-0.3, -0.1], [-0.3, 0.1]]])
    groups = SL.distinct_lines(poles, np.array([100.0, 90.0, 80.0]))
    assert groups[0] == groups[1] != groups[2]


def test_pieces_of_a_bent_edge_are_one_line():
    """A long edge bent by a lens comes out of the detector as a chain of pieces, each turned a
    little from the last: one line. Two parallel posts side by side stay two, and so do two edges
    at 10 degrees that meet end to end (a corner, not a bend)."""
    arc = np.array([[np.sin(a), np.cos(a) - 1.0] for a in np.radians(np.arange(-6.0, 6.1, 1.5))])
    arc = 0.6 * arc[:, ::-1] + [0.1, 0.0]  # x = 0.1 - bulge, y along the arc: a nearly vertical bent edge
    pieces = np.stack([arc[:-1], arc[1:]], axis=1)  # (8, 2, 2), each turned 1.5 degrees from the last
    lengths = np.full(len(pieces), 100.0)
    assert np.unique(SL.distinct_lines(pieces, lengths)).size == 1
    # Each piece's plane differs from its neighbour's by more than SAME_LINE_DEG: only the chain merges them.
    n = SL.plane_normals(pieces)
    assert np.degrees(np.arccos(np.abs(np.sum(n[:-1] * n[1:], axis=-1)))).min() > SL.SAME_LINE_DEG
    posts = np.array([[[0.2, -0.1], [0.2, 0.1]], [[0.25, -0.1], [0.25, 0.1]]])
    assert np.unique(SL.distinct_lines(posts, np.array([100.0, 100.0]))).size == 2
    t = np.radians(10.0)
    corner = np.array([[[0.0, -0.2], [0.0, 0.0]], [[0.0, 0.0], [0.2 * np.sin(t), 0.2 * np.cos(t)]]])
    assert np.unique(SL.distinct_lines(corner, np.array([100.0, 100.0]))).size == 2


# ------------------------------------------------------------------------------------ fusion


def test_scene_vertical_sets_the_roll_and_bounds_the_pitch():
    estimate = GravityEstimate.from_up(C.up_from_pitch_roll(20.0, 6.0), spread_deg=3.0)
    found = SL.SceneVertical(up=C.up_from_pitch_roll(40.0, -2.0), pitch_deg=40.0, roll_deg=-2.0, edges=30,
                             frames_used=8, frames_read=8, spread_deg=0.2)
    lo, hi = found.pitch_range_deg()
    # Hand-computed: tan(pitch) scales with the focal ratio, 0.5 .. 1.5.
    t = np.tan(np.radians(40.0))
    assert (lo, hi) == pytest.approx((np.degrees(np.arctan(0.5 * t)) - SL.PITCH_MARGIN_DEG,
                                      np.degrees(np.arctan(1.5 * t)) + SL.PITCH_MARGIN_DEG))
    bounded = with_scene_vertical(estimate, found, focal_known=False)
    assert bounded.roll_deg == pytest.approx(-2.0) and bounded.pitch_deg == pytest.approx(lo)  # 20 -> 22.3
    assert bounded.from_lines == ("pitch", "roll") and bounded.spread_deg == 3.0
    inside = with_scene_vertical(GravityEstimate.from_up(C.up_from_pitch_roll(35.0, 6.0)), found, focal_known=False)
    assert inside.pitch_deg == pytest.approx(35.0) and inside.from_lines == ("roll",)
    exact = with_scene_vertical(estimate, found, focal_known=True)
    assert angle_deg(exact.up, found.up) < 1e-9 and exact.from_lines == ("pitch", "roll") and exact.spread_deg == 0.0
    assert with_scene_vertical(estimate, SL.SceneVertical(None, why_not="x"), True) is estimate
    # A level camera's parallel verticals hold the pitch near 0 for any lens.
    level = SL.SceneVertical(up=C.up_from_pitch_roll(-2.0, 1.0), pitch_deg=-2.0, roll_deg=1.0)
    assert with_scene_vertical(estimate, level, focal_known=False).pitch_deg == pytest.approx(-1.0 + SL.PITCH_MARGIN_DEG,
                                                                                          abs=0.01)
    # The user's angles still win, angle by angle.
    told = with_known_tilt(inside, CameraTilt(roll_deg=1.0))
    assert told.roll_deg == 1.0 and told.from_lines == () and told.given == ("roll",)
    told_pitch = with_known_tilt(inside, CameraTilt(pitch_deg=30.0))
    assert told_pitch.roll_deg == pytest.approx(-2.0) and told_pitch.from_lines == ("roll",)
    assert told_pitch.to_dict()["from_lines"] == ["roll"]


def test_camera_line_names_each_angle_source():
    from model.gravity import GravityEstimate
    from motionet_cli.summary import _camera_line

    level = GravityEstimate.from_up(np.array([0.0, 1.0, 0.0]))
    nan = float("nan")
    assert _camera_line(level, (), (), False, nan) == ("pitch +0.0° (+ looks down; estimated), roll +0.0° (estimated); "
                                                        "pass --camera-pitch / --camera-roll if known")
    assert _camera_line(level, (), ("roll",), False, nan) == (
        "pitch +0.0° (+ looks down; estimated), roll +0.0° (from the scene's edges); pass --camera-pitch if known")
    assert _camera_line(level, (), ("pitch", "roll"), False, 2.0) == (
        "pitch +0.0° (+ looks down; bounded by the scene's edges), roll +0.0° (from the scene's edges); "
        "floor plane 2.0° from it; pass --camera-pitch if known")
    assert _camera_line(level, ("roll",), ("pitch",), False, nan) == (
        "pitch +0.0° (+ looks down; bounded by the scene's edges), roll +0.0° (given); pass --camera-pitch if known")
    assert _camera_line(level, (), ("pitch", "roll"), True, nan) == (
        "pitch +0.0° (+ looks down; from the scene's edges), roll +0.0° (from the scene's edges)")
    assert _camera_line(level, ("pitch",), ("roll",), False, nan) == (
        "pitch +0.0° (+ looks down; given), roll +0.0° (from the scene's edges)")


# ------------------------------------------------------------------------- the image path


def test_edges_found_in_drawn_frames_of_a_video(tmp_path):
    """The whole path on pixels: a fixed camera's scene drawn into an MJPG video, the edges found
    by OpenCV's detector on 8 frames, the performer's box left out, up within 0.3 degrees."""
    cv2 = pytest.importorskip("cv2")
    from detectors.scene_lines import find_line_segments, frame_indices
    from model.keypoints import Keypoints2D

    rng = np.random.default_rng(21)
    cam = SceneCamera(30.0, -7.0, yaw_deg=15.0, height_m=2.2)
    segs = scene_segments(cam, rng, verticals=20, horizontals=15, clutter=20, noise_px=0.0)
    img = draw_scene(segs)
    # The performer: a box of bright vertical strokes in the middle, leaning 20 degrees, which
    # must not count (their keypoints cover them).
    for x in range(600, 700, 12):
        cv2.line(img, (x, 250), (x + 55, 400), (255, 255, 255), 3, cv2.LINE_AA)
    path = tmp_path / "scene.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, cam.image_size)
    for _ in range(24):
        writer.write(img)
    writer.release()
    pts = np.zeros((24, 17, 3))
    pts[:, :, 0] = np.linspace(610, 740, 17)
    pts[:, :, 1] = np.linspace(260, 390, 17)
    pts[:, :, 2] = 0.9
    kp = Keypoints2D(pts, 30.0, cam.image_size)
    found = find_line_segments(path, kp)
    assert found.frames_read == 8 and set(found.frames) <= set(frame_indices(24).tolist())
    box_hits = (found.endpoints[..., 0].mean(axis=1) > 600) & (found.endpoints[..., 0].mean(axis=1) < 760) & \
               (found.endpoints[..., 1].mean(axis=1) > 240) & (found.endpoints[..., 1].mean(axis=1) < 410)
    assert not box_hits.any()
    answer = SL.scene_vertical(found, cam.focal_px, C.up_from_pitch_roll(38.0, -3.0))
    assert answer.found, answer.why_not
    assert angle_deg(answer.up, cam.up()) < 0.3


def test_frame_indices():
    from detectors.scene_lines import frame_indices

    assert frame_indices(0).size == 0
    assert frame_indices(3).tolist() == [0, 1, 2]
    assert frame_indices(100).tolist() == [0, 14, 28, 42, 57, 71, 85, 99]


# ------------------------------------------------------------------------------ the predictor


def test_the_predictor_takes_the_roll_from_the_edges_and_bounds_the_pitch(monkeypatch):
    """A gravity estimate of pitch 15, roll 6 against a scene seen from pitch 40, roll -3: the
    edges set the roll (-3) and lift the pitch to the lowest their range allows, which keeps the
    default network (22.3 degrees); with the focal length known the pitch is theirs (40) and the
    high-view network lifts it; the user's --camera-roll still wins; no edges, no change."""
    import torch

    from model import inference as I
    from model import view_experts as V
    from model.gravity import GravityConfig, GravityNet
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    nets = [MotioNet(NetworkConfig(channels=16, stages=2)).eval() for _ in range(2)]
    pred = I.Predictor(nets[0], refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))),
                       high_view=V.HighViewNetwork(nets[1]))
    monkeypatch.setattr(I, "estimate_gravity", lambda net, u, c: GravityEstimate.from_up(C.up_from_pitch_roll(15.0, 6.0)))
    cam = SceneCamera(40.0, -3.0, yaw_deg=30.0, height_m=2.5, focal_px=1000.0, image_size=(1920, 1080))
    edges = _clip(cam, np.random.default_rng(4))
    rng = np.random.default_rng(3)
    uv = 0.01 * rng.standard_normal((40, 17, 2)) + np.linspace(-0.15, 0.15, 17)[None, :, None] * [0.3, 1.0]
    px = C.normalised_to_pixels(uv, (1920, 1080), 1000.0)
    kp = Keypoints2D(np.concatenate([px, np.full((40, 17, 1), 0.9)], axis=-1), 30.0, (1920, 1080))

    pred.predict(kp, focal_px=1000.0, scene_lines=edges)
    g = pred.last_gravity
    lo, _ = pred.last_scene_vertical.pitch_range_deg()
    assert pred.last_scene_vertical.found and g.roll_deg == pytest.approx(-3.0, abs=0.3)
    assert g.pitch_deg == pytest.approx(lo) and 20.0 < lo < 25.0 and g.from_lines == ("pitch", "roll")
    assert pred.last_network == V.DEFAULT_NETWORK  # 22.3 degrees: still the default network

    pred.predict(kp, focal_px=1000.0, scene_lines=edges, pitch_from_lines=True)
    assert pred.last_gravity.pitch_deg == pytest.approx(40.0, abs=0.3) and pred.last_network == V.HIGH_VIEW_NETWORK

    pred.predict(kp, focal_px=1000.0, scene_lines=edges, camera_tilt=CameraTilt(roll_deg=1.0))
    assert pred.last_gravity.roll_deg == 1.0 and pred.last_gravity.from_lines == ("pitch",)

    pred.predict(kp, focal_px=1000.0)
    assert pred.last_scene_vertical is None and pred.last_gravity.from_lines == ()
    assert (pred.last_gravity.pitch_deg, pred.last_gravity.roll_deg) == pytest.approx((15.0, 6.0))


# ----------------------------------------------------------------------------- the command line


@pytest.mark.parametrize("flag", [[], ["--focal", "900"], ["--no-scene-lines"],
                                  ["--camera-pitch", "10", "--camera-roll", "0"], ["--camera-space"]])
def test_video_reads_the_scene_unless_told_not_to(tmp_path, monkeypatch, capsys, flag):
    """`motionet video` hands the predictor the scene's edges (blank fake frames: none found, and
    the summary says so); --no-scene-lines, both camera angles given or --camera-space skip the
    search. `motionet keypoints` has no frames to read."""
    from motionet_cli.app import main
    from tests.test_cli_fakes import FakePredictor, install_fake_video_stack, write_fake_video

    monkeypatch.setenv("COLUMNS", "250")
    predictor = FakePredictor()
    install_fake_video_stack(monkeypatch, predictor)
    clip = write_fake_video(tmp_path / "clip.mp4", 12)
    code = main(["video", str(clip), "-o", str(tmp_path / "clip.bvh"), *flag])
    out, err = capsys.readouterr()
    assert code == 0, err
    edges = predictor.calls[-1]["scene_lines"]
    if flag and flag[0] != "--focal":
        assert edges is None and "scene edges" not in out
    else:
        assert isinstance(edges, SL.LineSegments) and edges.count == 0 and edges.frames_read == 8
        # Without --focal the edges only bound the pitch; with it they set it.
        assert predictor.calls[-1]["pitch_from_lines"] is bool(flag)


def test_frame_keeper_keeps_the_wanted_frames_as_they_pass():
    """Every frame passes unchanged; small grey copies of the wanted ones stay (a 2000 px frame
    shrunk to 1280); the detector sees a one-time iterator, as it would the decoder's."""
    from detectors.scene_lines import FrameKeeper, MAX_SIDE_PX
    from detectors.stride import can_reread

    frames = [np.full((1000, 2000, 3), i, np.uint8) for i in range(5)]
    keeper = FrameKeeper(iter(frames), np.array([0, 3]))
    assert not can_reread(keeper)
    passed = list(keeper)
    assert len(passed) == 5 and all(p is f for p, f in zip(passed, frames))
    assert sorted(keeper.kept) == [0, 3]
    grey, scale = keeper.kept[3]
    assert grey.shape == (640, MAX_SIDE_PX) and scale == pytest.approx(0.64) and int(grey[0, 0]) == 3


def test_reading_with_another_focal_keeps_the_roll_and_stays_in_the_pitch_range():
    """Property: an up read with the focal length f is, read with r f, the ray (x, y, z r); its
    roll is the same and its pitch lies in `pitch_range_deg` for r in the range."""
    from hypothesis import given, strategies as st

    @given(st.floats(-60.0, 75.0), st.floats(-30.0, 30.0), st.floats(0.5, 1.5))
    def check(pitch, roll, ratio):
        up = C.up_from_pitch_roll(pitch, roll)
        found = SL.SceneVertical(up=up, pitch_deg=pitch, roll_deg=roll)
        other = np.array([up[0], up[1], up[2] * ratio])
        p2, r2 = C.pitch_roll_deg(other / np.linalg.norm(other))
        assert float(r2) == pytest.approx(roll, abs=1e-9)
        lo, hi = found.pitch_range_deg()
        assert lo - 1e-9 <= float(p2) <= hi + 1e-9
        assert lo <= pitch <= hi  # ratio 1 is inside the range

    check()


def test_letterbox_and_pillarbox_bars_are_not_scene_edges():
    """A scene seen from 35 degrees above with roll 8, pillarboxed and letterboxed in black: the
    bars' straight inner edges (the frame's verticals, a level camera's) are cut off, and the
    answer is the scene's."""
    from detectors.scene_lines import content_box, segments_in_frame
    import cv2

    rng = np.random.default_rng(8)
    cam = SceneCamera(35.0, 8.0, yaw_deg=5.0, height_m=2.5)
    img = draw_scene(scene_segments(cam, rng, verticals=20, horizontals=10, clutter=10, noise_px=0.0))
    img[:, :160] = 0
    img[:, -160:] = 0
    img[:60] = 0
    img[-60:] = 0
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert content_box(grey) == ((162, 62), (1280 - 162, 720 - 62))
    ends = segments_in_frame(grey, 1.0, cam.image_size, cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD))
    assert not np.any(np.all(np.abs(ends[..., 0] - 160) < 3, axis=1))  # no edge along a bar
    segs = SL.LineSegments(np.concatenate([ends] * 8), np.repeat(np.arange(8), len(ends)), cam.image_size, 8)
    found = SL.scene_vertical(segs, cam.focal_px, C.up_from_pitch_roll(30.0, 3.0))
    assert found.found and angle_deg(found.up, cam.up()) < 0.5
    assert content_box(np.full((100, 200), 40, np.uint8)) == ((0, 0), (200, 100))  # all flat: keep all


def test_keypoints_read_the_scene_of_their_video(tmp_path, monkeypatch, capsys):
    """`motionet keypoints DIR --scene-video FILE`: the video's size becomes the image size,
    its edges go to the predictor; a size that disagrees with --image-size, or a file that is
    not there, is one line naming the video."""
    from motionet_cli.app import main
    from tests.test_cli_fakes import FakePredictor, install_fake_video_stack, write_fake_video, write_openpose_folder

    monkeypatch.setenv("COLUMNS", "250")
    predictor = FakePredictor()
    install_fake_video_stack(monkeypatch, predictor)
    folder = write_openpose_folder(tmp_path / "kp", 12)
    clip = write_fake_video(tmp_path / "clip.mp4", 12)  # the fake decoder's frames are 640x480
    out = tmp_path / "a.bvh"
    assert main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--scene-video", str(clip)]) == 0, \
        capsys.readouterr().err
    call = predictor.calls[-1]
    assert tuple(call["kp"].image_size) == (640, 480)
    assert isinstance(call["scene_lines"], SL.LineSegments) and call["scene_lines"].image_size == (640, 480)
    assert call["scene_lines"].frames_read == 8
    capsys.readouterr()
    code = main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--scene-video", str(clip),
                 "--image-size", "1920x1080"])
    err = capsys.readouterr().err
    assert code == 2 and "differs from the video's 640x480" in err and "clip.mp4" in err and len(err.strip().splitlines()) == 1
    code = main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--scene-video", str(tmp_path / "none.mp4")])
    err = capsys.readouterr().err
    assert code == 2 and "none.mp4" in err and "--scene-video: no such file" in err
    main(["keypoints", str(folder), "--fps", "30", "-o", str(out)])
    assert predictor.calls[-1]["scene_lines"] is None  # no video, no edges


def test_a_mildly_bent_scene_gives_no_far_off_up(tmp_path, monkeypatch):
    """The first camera of `bench_scene_lines.py --distortions` (0.5 m high, looking down 31
    degrees): drawn straight, its scene has too few vertical edges to answer. Drawn through a
    lens with 2 % barrel distortion (`lens_distortion.distort`, k1 = -0.02), its long
    edges come out of the detector as chains of pieces; counted one by one (pieces not chained,
    as before) they gather at a false vanishing point 14.4 degrees off, and as one line each
    there is no answer (bench/RESULTS.md 24)."""
    from detectors.scene_lines import find_line_segments
    from model.keypoints import Keypoints2D
    from model.synthetic_scene import write_scene_video

    rng = np.random.default_rng(0)  # the bench's first camera, scene and prior, drawn in its order
    cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
    segs = scene_segments(cam, rng, verticals=12, horizontals=12, clutter=20, noise_px=0.0)
    prior = C.up_from_pitch_roll(cam.pitch_deg + rng.normal(0, 5), cam.roll_deg + rng.normal(0, 3))
    found = {}
    for k1 in (0.0, -0.02):
        path = tmp_path / f"bent{k1:g}.avi"
        write_scene_video(draw_scene(segs, distortion_k1=k1), path)
        found[k1] = find_line_segments(path, Keypoints2D(np.zeros((24, 17, 3)), 30.0, cam.image_size))
    assert not SL.scene_vertical(found[0.0], cam.focal_px, prior).found
    assert not SL.scene_vertical(found[-0.02], cam.focal_px, prior).found
    monkeypatch.setattr(SL, "BENT_OFFSET_PX", -1.0)  # no chains: each piece its own line
    unchained = SL.scene_vertical(found[-0.02], cam.focal_px, prior)
    assert unchained.found and angle_deg(unchained.up, cam.up()) > 10.0


def test_radial_distortion_by_hand():
    """k1 = -0.1 moves a corner 10 % of the half-diagonal toward the centre, the centre not at
    all, and a point halfway out by 0.1 x 0.5^2 = 2.5 % of its own distance; `undistort` takes
    it back."""
    from model.lens_distortion import distort, undistort

    px = np.array([[0.0, 0.0], [640.0, 360.0], [320.0, 180.0]])
    bent = distort(px, (1280, 720), -0.1)
    np.testing.assert_allclose(bent, [[64.0, 36.0], [640.0, 360.0], [328.0, 184.5]])
    np.testing.assert_allclose(undistort(bent, (1280, 720), -0.1), px, atol=1e-3)
