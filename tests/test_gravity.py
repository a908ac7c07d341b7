"""The virtual camera, the widened training cameras and the gravity estimate, against geometry
computed independently (3D points projected by hand, an upright T-pose, known rotations)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model import camera as C
from model import skeleton as S
from model.errors import InputError
from model.gravity import GravityConfig, GravityEstimate, GravityNet, estimate_gravity, load_gravity, save_gravity
from model.synthetic import walking_library


def _project(points: np.ndarray) -> np.ndarray:
    return points[..., :2] / -points[..., 2:3]


def test_look_at_matrix_turns_the_axis_onto_the_ray():
    for ray in ([0.3, -0.2, -1.0], [0.0, 0.0, -1.0], [-0.5, 0.4, -1.0]):
        m = C.look_at_matrix(np.array(ray))
        np.testing.assert_allclose(m @ [0.0, 0.0, -1.0], np.array(ray) / np.linalg.norm(ray), atol=1e-12)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)


def test_rotate_normalised_is_the_image_of_a_turned_camera():
    rng = np.random.default_rng(0)
    points = rng.uniform([-1, -1, -6], [1, 1, -4], size=(50, 3))
    turn = Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix()
    expected = _project(points @ turn.T)  # the same points seen by a camera rotated by turn^T
    np.testing.assert_allclose(C.rotate_normalised(_project(points), turn), expected, atol=1e-12)


def test_rectify_centres_the_performer_and_keeps_missing_joints_at_zero():
    rng = np.random.default_rng(1)
    uv = 0.3 + 0.01 * rng.standard_normal((20, 17, 2))
    conf = np.ones((20, 17))
    conf[3, 5] = 0.0
    uv[3, 5] = 0.0
    out, turn = C.rectify_to_subject(uv, conf)
    assert abs(np.median(out[:, 0, 0])) < 2e-3 and abs(np.median(out[:, 0, 1])) < 2e-3
    assert np.all(out[3, 5] == 0.0)
    back = C.rotate_normalised(out, turn)
    np.testing.assert_allclose(back[conf > 0], uv[conf > 0], atol=1e-12)


@pytest.mark.parametrize("pitch, roll", [(40.0, 0.0), (-15.0, 10.0), (55.0, -12.0)])
def test_pitch_and_roll_read_back_from_the_view_rotation(pitch, roll):
    q = torch.tensor(Rotation.from_euler("ZXY", [roll, pitch, 33.0], degrees=True).as_quat()[[3, 0, 1, 2]])
    # random_view_rotation composes roll (Z) * pitch (X) * yaw (Y), as the Euler sequence above.
    up = C.up_in_camera(q[None].float()).numpy()[0]
    p, r = C.pitch_roll_deg(up)
    assert float(p) == pytest.approx(pitch, abs=1e-4) and float(r) == pytest.approx(roll, abs=1e-4)


def test_wide_cameras_cover_the_ranges_and_label_up_correctly():
    """An upright T-pose seen by the widened cameras: head minus ankle centre is world up, so it
    must match the batch's up label; pitch, roll and the off-centre position span their ranges."""
    from model.sampler import Sampler, SamplerConfig

    sampler = Sampler(walking_library(clips=2, frames=60), SamplerConfig(camera=C.WIDE_CAMERAS), seed=3)
    batch = sampler.sample_tpose(400, frames=2)
    pos = batch.positions[:, 0].numpy().astype(np.float64)
    body_up = pos[:, S.JOINT_INDEX["head"]] - pos[:, list(S.FEET)].mean(axis=1)
    body_up /= np.linalg.norm(body_up, axis=-1, keepdims=True)
    np.testing.assert_allclose(body_up, batch.up.numpy(), atol=1e-4)
    pitch, roll = C.pitch_roll_deg(batch.up.numpy())
    # Off-axis the pitch of the turned camera spreads past the nominal range a little.
    assert pitch.min() < -15 and pitch.max() > 55 and np.abs(roll).max() > 12
    root_uv = batch.uv[:, 0, 0].numpy()
    assert np.abs(root_uv[:, 0]).max() > 0.25 and np.abs(root_uv[:, 1]).max() > 0.12
    assert np.abs(root_uv[:, 0]).max() < 0.45


def test_default_cameras_draw_the_same_stream_as_before():
    """The widening is opt-in: the default camera ranges draw no extra random numbers."""
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    a = C.random_view_rotation(8, C.CameraRanges(), g1)
    assert C.random_off_centre_rotation(8, C.CameraRanges(), g1) is None
    b = C.random_view_rotation(8, C.CameraRanges(), g2)
    assert torch.equal(a, b) and torch.equal(g1.get_state(), g2.get_state())


def test_estimate_turns_with_the_camera(tmp_path):
    """Seen off-centre, the same keypoints give the same estimate turned by the camera turn
    (the network only ever sees the virtual camera); save/load keeps the numbers."""
    torch.manual_seed(0)
    net = GravityNet(GravityConfig(channels=16, dilations=(1, 2))).eval()
    rng = np.random.default_rng(2)
    uv = 0.02 * rng.standard_normal((40, 17, 2))
    uv[:, 1:] += np.linspace(-0.1, 0.1, 16)[None, :, None]
    conf = np.ones((40, 17))
    turn = C.look_at_matrix(np.array([0.25, 0.15, -1.0]))
    moved = C.rotate_normalised(uv, turn)
    a, b = estimate_gravity(net, uv, conf), estimate_gravity(net, moved, conf)
    assert np.linalg.norm(a.up) == pytest.approx(1.0)
    centred, _ = C.rectify_to_subject(uv, conf)
    expected = C.rectify_to_subject(uv, conf)[1] @ estimate_gravity(net, centred, conf).up
    np.testing.assert_allclose(a.up, expected, atol=1e-5)
    back = C.rectify_to_subject(moved, conf)[1] @ C.rectify_to_subject(uv, conf)[1].T
    np.testing.assert_allclose(b.up, back @ a.up, atol=1e-4)
    save_gravity(net, tmp_path / "g.pt", {"note": "test"})
    again = estimate_gravity(load_gravity(tmp_path / "g.pt"), uv, conf)
    np.testing.assert_allclose(again.up, a.up, atol=1e-7)


def test_bad_gravity_files_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="no such gravity weights file"):
        load_gravity(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a motionet gravity weights file"):
        load_gravity(tmp_path / "junk.pt")


def test_estimate_from_up_reports_pitch_and_roll():
    est = GravityEstimate.from_up(np.array([0.0, np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))]) * 3.0)
    assert est.pitch_deg == pytest.approx(30.0) and est.roll_deg == pytest.approx(0.0, abs=1e-9)
    assert np.linalg.norm(est.up) == pytest.approx(1.0)


def test_hold_probability_gives_still_windows():
    """hold_probability 1: every window is one frame held still (the 2D does not change); 0:
    the walk moves."""
    from model.sampler import Sampler, SamplerConfig

    lib = walking_library(clips=2, frames=80)
    held = Sampler(lib, SamplerConfig(hold_probability=1.0), seed=0).sample(4, frames=30, clean=True)
    assert torch.allclose(held.uv, held.uv[:, :1].expand_as(held.uv), atol=1e-6)
    moving = Sampler(lib, SamplerConfig(), seed=0).sample(4, frames=30, clean=True)
    assert not torch.allclose(moving.uv, moving.uv[:, :1].expand_as(moving.uv), atol=1e-3)


def test_camera_space_output_skips_the_gravity_estimate():
    """`motionet video --camera-space` has no use for world up: the pipeline asks the predictor
    not to estimate it, and gets the same camera-frame motion."""
    from model.inference import Predictor
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig
    from motionet_cli import pipeline as P
    from motionet_cli.progress import Reporter

    torch.manual_seed(0)
    predictor = Predictor(MotioNet(NetworkConfig(channels=16, stages=2)).eval(), source="random-init", refine=None,
                          gravity=GravityNet(GravityConfig(channels=16, dilations=(1, 2))).eval())
    pts = np.zeros((30, 17, 3))
    pts[..., :2] = S.tpose_positions(np.full(10, 0.2))[:, :2] * np.array([300, -300]) + [320, 240]
    pts[..., 2] = 0.9
    kp = Keypoints2D(pts, 30.0, (640, 480), "test")
    world, _, _, _ = P.estimate_motion(kp, predictor, P.PipelineOptions(foot_ik=False), Reporter())
    assert predictor.last_gravity is not None
    camera, _, _, _ = P.estimate_motion(kp, predictor, P.PipelineOptions(camera_space=True, foot_ik=False), Reporter())
    assert predictor.last_gravity is None
    direct = predictor.predict(kp, height_m=P.resolve_height(None)[0])
    np.testing.assert_allclose(camera.root_positions, direct.root_positions, atol=1e-9)
