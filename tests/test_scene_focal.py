"""The focal length from the scene's horizontal edges (`model.scene_focal`), checked against
scenes of known geometry (`model.synthetic_scene`): a camera of known pitch, roll and focal
length over posts, walls along two perpendicular directions, clutter and sloping edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model import camera as C
from model import scene_focal as SF
from model import scene_lines as SL
from model.synthetic_scene import SceneCamera, fixed_camera_frames


def _focal_of(cam: SceneCamera, read_ratio: float, seed: int, **scene) -> tuple[SL.SceneVertical, SF.SceneFocal]:
    """Up and the focal length of a fixed camera's scene, read with `read_ratio` times the true
    focal length, from a prior 5 degrees off in pitch and 3 in roll."""
    edges = fixed_camera_frames(cam, np.random.default_rng(seed), **scene)
    read = cam.focal_px * read_ratio
    vertical = SL.scene_vertical(edges, read, C.up_from_pitch_roll(cam.pitch_deg + 5.0, cam.roll_deg - 3.0))
    assert vertical.found
    return vertical, SF.scene_focal(edges, read, vertical.up)


def test_up_at_another_focal_ratio_by_hand():
    """Up read at pitch 45 and roll 10 is, with a focal twice as long, at pitch atan(2 tan 45) =
    63.435 degrees and the same roll; ratio 1 changes nothing."""
    up = C.up_from_pitch_roll(45.0, 10.0)
    pitch, roll = C.pitch_roll_deg(SL.up_at_focal_ratio(up, 2.0))
    assert pitch == pytest.approx(math.degrees(math.atan(2.0)), abs=1e-9) and roll == pytest.approx(10.0, abs=1e-9)
    np.testing.assert_allclose(SL.up_at_focal_ratio(up, 1.0), up, atol=1e-12)
    # The vertical answer turns the same way.
    sv = SL.SceneVertical(up=up, pitch_deg=45.0, roll_deg=10.0).read_with_focal_ratio(2.0)
    assert sv.pitch_deg == pytest.approx(63.4349488, abs=1e-6) and sv.roll_deg == pytest.approx(10.0)


def test_wall_directions_are_horizontal_and_square_at_their_ratio():
    """At each ratio r, the two directions (written as seen with the read focal: z / r) are, once
    turned back (z r), perpendicular to each other and to up at that ratio."""
    up_read = C.up_from_pitch_roll(30.0, -8.0)
    logs = np.log([0.5, 1.0, 2.0])
    d = SF.wall_directions(up_read, logs, np.array([0.0, 17.0, 63.0]))  # (3, 3, 2, 3)
    for i, r in enumerate(np.exp(logs)):
        true = d[i] * np.array([1.0, 1.0, r])
        true /= np.linalg.norm(true, axis=-1, keepdims=True)
        up = SL.up_at_focal_ratio(up_read, r)
        np.testing.assert_allclose(true @ up, 0.0, atol=1e-12)
        np.testing.assert_allclose(np.sum(true[:, 0] * true[:, 1], axis=-1), 0.0, atol=1e-12)


@pytest.mark.parametrize("read_ratio", [1.0, 1.0 / 1.59, 1.59])
@pytest.mark.parametrize("pitch, roll, yaw", [(-15.0, 8.0, 30.0), (20.0, -12.0, 125.0), (45.0, 5.0, 200.0),
                                              (60.0, -15.0, 320.0)])
def test_the_focal_length_comes_back_from_two_walls(pitch, roll, yaw, read_ratio):
    """Read with the true focal, or with one 1.59x too long or too short (a phone's wide lens
    read with the default), the walls' two directions give the focal length within 2 % and the
    pitch within 0.5 degrees, where reading with the wrong focal alone is off by up to 12
    degrees."""
    cam = SceneCamera(pitch, roll, yaw, height_m=1.6, focal_px=1200.0, image_size=(1280, 720))
    vertical, focal = _focal_of(cam, read_ratio, seed=int(abs(pitch * 7 + yaw)), horizontals=16)
    assert focal.found, focal.why_not
    assert focal.focal_px == pytest.approx(1200.0, rel=0.02)
    assert C.pitch_roll_deg(focal.up)[0] == pytest.approx(pitch, abs=0.5)
    assert C.pitch_roll_deg(focal.up)[1] == pytest.approx(roll, abs=0.3)
    assert vertical.read_with_focal_ratio(focal.ratio).pitch_deg == pytest.approx(pitch, abs=0.5)
    assert 0.0 < focal.log_error <= SF.MAX_LOG_RATIO_ERROR and focal.frames_used >= 3
    assert "px from" in focal.summary()


def test_many_cameras_no_wrong_focal():
    """40 random cameras of the widened range over posts, walls and clutter, read with focal
    lengths 0.6-1.7x off: at least half answer, and every answer is within 3 %."""
    rng = np.random.default_rng(11)
    found, errors = 0, []
    for _ in range(40):
        cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
        edges = fixed_camera_frames(cam, rng)
        read = cam.focal_px * math.exp(rng.uniform(math.log(0.6), math.log(1.7)))
        vertical = SL.scene_vertical(edges, read, cam.up())
        if not vertical.found:
            continue
        focal = SF.scene_focal(edges, read, vertical.up)
        if focal.found:
            found += 1
            errors.append(abs(focal.focal_px / cam.focal_px - 1.0))
    assert found >= 20  # 23 of the 40 (the four lines each wall direction needs, RESULTS 23)
    assert max(errors) < 0.03


@pytest.mark.parametrize("scene", [dict(horizontals=0, clutter=40), dict(horizontals=0, clutter=20, sloped=8)])
def test_no_walls_no_focal(scene):
    """Posts and clutter, or posts, clutter and a sloping family (a roof line) without walls: the
    vertical edges settle up, but no focal length is made up, across 20 cameras."""
    rng = np.random.default_rng(5)
    answered = 0
    for _ in range(20):
        cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
        edges = fixed_camera_frames(cam, rng, **scene)
        vertical = SL.scene_vertical(edges, cam.focal_px, cam.up())
        if vertical.found:
            answered += 1
            focal = SF.scene_focal(edges, cam.focal_px, vertical.up)
            assert not focal.found and focal.why_not
            assert focal.summary().startswith("none: ")
    assert answered >= 15


def test_a_sloping_family_beside_a_wall_square_to_it_is_not_taken_for_a_wall():
    """A roof line rising 25 degrees along X, beside walls along X and Z, seen from a camera turned
    so that the walls along Z run across the view: the roof and the Z walls are at right angles
    and both can look horizontal at a wrong focal length (an earlier version read 1.90x the true
    one here). Either no answer, or the true one."""
    cam = SceneCamera(-13.8, -8.55, 287.7, height_m=1.8, focal_px=1469.0)
    for seed in range(4):
        edges = fixed_camera_frames(cam, np.random.default_rng(seed), sloped=8, slope_deg=25.0)
        vertical = SL.scene_vertical(edges, cam.focal_px, cam.up())
        focal = SF.scene_focal(edges, cam.focal_px, vertical.up)
        assert not focal.found or abs(focal.ratio - 1.0) < 0.03


def test_a_wall_square_to_the_view_cannot_check_the_focal():
    """Walls along the camera's own axes (yaw 0): the wall across the view has its vanishing
    point at infinity and fits every focal length, so the pair rests on one direction alone, which
    cannot be checked: no answer."""
    cam = SceneCamera(35.0, 4.0, 0.0, height_m=2.0, focal_px=1100.0)
    _, focal = _focal_of(cam, 1.3, seed=2, horizontals=16)
    assert not focal.found


def test_a_level_camera_with_walls_square_to_each_other():
    """A level camera's verticals are parallel and its horizon passes through the centre for any
    focal length; then only the walls' right angle fixes it. A corner seen at 40 degrees gives it."""
    cam = SceneCamera(0.0, 3.0, 40.0, height_m=1.5, focal_px=1300.0)
    _, focal = _focal_of(cam, 1.0 / 1.4, seed=8, horizontals=20)
    assert not focal.found or focal.focal_px == pytest.approx(1300.0, rel=0.03)


def test_the_same_edges_give_the_same_answer():
    cam = SceneCamera(25.0, -5.0, 75.0, focal_px=1000.0)
    a = _focal_of(cam, 1.2, seed=3)[1]
    b = _focal_of(cam, 1.2, seed=3)[1]
    assert a.found and a.ratio == b.ratio


def test_points_at_agrees_with_image_angle():
    """The squared-sine test is the image angle's test without the arccos."""
    rng = np.random.default_rng(0)
    ends = rng.uniform(-0.5, 0.5, (50, 2, 2))
    dirs = rng.normal(size=(30, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    tol = rng.uniform(0.5, 20.0, 50)
    angle = SL.image_angle_deg(ends, dirs)
    fast = SF._points_at(ends, dirs, tol)
    clear = np.abs(angle - tol[:, None]) > 1e-6
    np.testing.assert_array_equal(fast[clear], (angle <= tol[:, None])[clear])
    assert fast.any() and not fast.all()


def test_the_predictor_reads_with_the_scene_focal_only_when_asked(monkeypatch, network_inputs):
    """A scene seen from pitch 40 with a 1000 px lens, read with an assumed 1600 px: the focal
    length is looked for either way (`last_scene_focal`), but only with `focal_from_scene` does
    it replace the assumed one: then the pitch is the edges' (40, which picks the high-view
    network) and the networks read keypoints normalised with it (a point 100 px right of the
    centre at 0.1, not 0.0625)."""
    import torch

    from model import inference as I
    from model import view_experts as V
    from model.gravity import GravityConfig, GravityEstimate, GravityNet
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    nets = [MotioNet(NetworkConfig(channels=16, stages=2)).eval() for _ in range(2)]
    pred = I.Predictor(nets[0], refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))),
                       high_view=V.HighViewNetwork(nets[1]))
    monkeypatch.setattr(I, "estimate_gravity", lambda net, u, c: GravityEstimate.from_up(C.up_from_pitch_roll(30.0, 2.0)))
    seen = network_inputs
    cam = SceneCamera(40.0, -3.0, yaw_deg=30.0, height_m=2.5, focal_px=1000.0, image_size=(1920, 1080))
    edges = fixed_camera_frames(cam, np.random.default_rng(1), horizontals=16)
    px = np.zeros((30, 17, 3))
    px[..., 0], px[..., 1], px[..., 2] = 960.0 + np.linspace(-60, 100, 17), 540.0 + np.linspace(-200, 200, 17), 0.9

    kp = Keypoints2D(px, 30.0, (1920, 1080))
    pred.predict(kp, focal_px=1600.0, scene_lines=edges)
    assert pred.last_scene_focal.found and pred.last_scene_focal.focal_px == pytest.approx(1000.0, rel=0.03)
    assert pred.last_focal_px == 1600.0 and pred.last_gravity.pitch_deg < 39.0  # bounded only
    assert seen[-1][0, 16, 0] == pytest.approx(100.0 / 1600.0)

    pred.predict(kp, focal_px=1600.0, scene_lines=edges, focal_from_scene=True)
    assert pred.last_focal_px == pytest.approx(pred.last_scene_focal.focal_px)
    assert pred.last_gravity.pitch_deg == pytest.approx(40.0, abs=0.5) and pred.last_gravity.from_lines == ("pitch", "roll")
    assert pred.last_network == V.HIGH_VIEW_NETWORK
    assert seen[-1][0, 16, 0] == pytest.approx(100.0 / pred.last_focal_px)

    # A focal length the user gave is kept, and the horizontal edges are not searched.
    pred.predict(kp, focal_px=1000.0, scene_lines=edges, pitch_from_lines=True, focal_from_scene=True)
    assert pred.last_scene_focal is None and pred.last_focal_px == 1000.0


def test_the_command_line_takes_the_scene_focal_by_default(tmp_path, monkeypatch, capsys):
    """The scene's focal length is taken wherever the scene's edges are read and no focal length
    is given (bench/RESULTS.md 30); `--no-focal-from-scene` only reports it. Not asked either
    way, --focal, --no-scene-lines, --camera-space, both camera angles or keypoints without
    --scene-video turn it off without a word; asked for with `--focal-from-scene`, each is one
    line saying why nothing would be read."""
    from motionet_cli.app import main
    from tests.test_cli_fakes import FakePredictor, install_fake_video_stack, write_fake_video, write_openpose_folder

    monkeypatch.setenv("COLUMNS", "250")
    predictor = FakePredictor()
    install_fake_video_stack(monkeypatch, predictor)
    clip = write_fake_video(tmp_path / "clip.mp4", 12)
    out = tmp_path / "clip.bvh"
    assert main(["video", str(clip), "-o", str(out)]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is True and predictor.calls[-1]["pitch_from_lines"] is False
    assert main(["video", str(clip), "-o", str(out), "--no-focal-from-scene"]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is False
    assert main(["video", str(clip), "-o", str(out), "--focal-from-scene"]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is True
    capsys.readouterr()
    cases = ((["--focal", "900"], "--focal-from-scene and --focal both set the focal length"),
             (["--no-scene-lines"], "which --no-scene-lines leaves unread"),
             (["--camera-space"], "which --camera-space leaves unread"),
             (["--camera-pitch", "5", "--camera-roll", "0"], "which --camera-pitch with --camera-roll"))
    for extra, says in cases:
        assert main(["video", str(clip), "-o", str(out), *extra]) == 0
        assert predictor.calls[-1]["focal_from_scene"] is False
        capsys.readouterr()
        code = main(["video", str(clip), "-o", str(out), "--focal-from-scene", *extra])
        err = capsys.readouterr().err
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    folder = write_openpose_folder(tmp_path / "kp", 12)
    assert main(["keypoints", str(folder), "--fps", "30", "-o", str(out)]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is False
    capsys.readouterr()
    code = main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--focal-from-scene"])
    err = capsys.readouterr().err
    assert code == 2 and "--scene-video" in err and len(err.strip().splitlines()) == 1
    assert main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--scene-video", str(clip)]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is True
    assert main(["keypoints", str(folder), "--fps", "30", "-o", str(out), "--no-focal-from-scene",
                 "--scene-video", str(clip)]) == 0
    assert predictor.calls[-1]["focal_from_scene"] is False
