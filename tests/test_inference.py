"""Inference (windowing, frame-rate round trip, errors) and held-out evaluation metrics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model.keypoints import Keypoints2D
from model import camera as C
from model import inference as I
from model import skeleton as S
from model.errors import InputError
from model.evaluate import angular_speed_deg, evaluate, procrustes_align
from model.network import MotioNet, NetworkConfig
from model.synthetic import walking_library


@pytest.fixture(scope="module")
def predictor():
    torch.manual_seed(0)
    net = MotioNet(NetworkConfig(channels=16, stages=2))
    return I.Predictor(net.eval(), source="random-init", refine=None)  # the network alone; model.refine has its own tests


def _keypoints(T=90, fps=30.0, size=(640, 480)):
    rng = np.random.default_rng(0)
    base = S.tpose_positions(np.full(10, 0.2))[:, :2] * np.array([200, -200]) + [320, 240]
    pts = np.zeros((T, 17, 3))
    pts[..., :2] = base + rng.normal(0, 2, (T, 17, 2)) + np.linspace(0, 50, T)[:, None, None]
    pts[..., 2] = 0.9
    return Keypoints2D(pts, fps, size, "test")


@pytest.mark.parametrize("dilated", [False, True])
def test_windowed_inference_equals_single_pass(predictor, monkeypatch, dilated):
    if dilated:  # 3 stages dilated 1, 3, 9: a 53-frame receptive field, wider than the window
        torch.manual_seed(0)
        predictor = I.Predictor(MotioNet(NetworkConfig(channels=16, stages=3, dilation_growth=3)).eval(), source="random-init")
    kp = _keypoints(T=150)
    uv = C.pixels_to_normalised(kp.xy, kp.image_size, 800.0)
    conf = kp.confidence
    whole = predictor.predict_normalised(uv, conf)
    monkeypatch.setattr(I, "WINDOW", 40)
    windowed = predictor.predict_normalised(uv, conf)
    for a, b in zip(whole, windowed):
        assert np.allclose(a, b, atol=1e-5)


def test_predict_keeps_one_frame_per_input_frame_at_any_fps(predictor):
    for fps, T in ((30.0, 90), (25.0, 77), (60.0, 151)):
        motion = predictor.predict(_keypoints(T=T, fps=fps), height_m=1.8)
        assert motion.num_frames == T and motion.fps == fps
        motion.check_finite()
        assert S.stature(motion.bones) == pytest.approx(1.8)
        assert np.all(motion.root_positions[:, 2] < 0)  # in front of the camera


def test_root_follows_the_2d_root(predictor):
    """The root reprojects onto the 2D root the networks read: the keypoints' own with the
    smoothing off, and their smoothed track by default (`Predictor.keypoint_window`)."""
    from model.keypoint_smoothing import smooth_keypoints

    kp = _keypoints(T=60)
    motion = predictor.predict(kp, focal_px=700.0)
    uv = motion.root_positions[:, :2] / -motion.root_positions[:, 2:3]
    px = C.normalised_to_pixels(uv, kp.image_size, 700.0)
    assert np.allclose(px, smooth_keypoints(kp.xy, kp.confidence, predictor.keypoint_window)[:, 0], atol=1e-3)
    assert not np.allclose(px, kp.xy[:, 0], atol=0.1)  # the 2 px jitter is smoothed away
    raw = I.Predictor(predictor.net, source="random-init", refine=None)
    raw.keypoint_window = 0
    motion = raw.predict(kp, focal_px=700.0)
    uv = motion.root_positions[:, :2] / -motion.root_positions[:, 2:3]
    assert np.allclose(C.normalised_to_pixels(uv, kp.image_size, 700.0), kp.xy[:, 0], atol=1e-3)


def test_resample_quaternions_matches_scipy_slerp():
    from scipy.spatial.transform import Slerp

    key = Rotation.from_rotvec(np.linspace(0, 1.5, 10)[:, None] * [0.3, 1, 0.2])
    q = key.as_quat()[:, [3, 0, 1, 2]][:, None]
    out = I.resample_quaternions(q, 10.0, 22, 24.0)
    ref = Slerp(np.arange(10) / 10.0, key)(np.arange(22) / 24.0).as_quat()[:, [3, 0, 1, 2]]
    assert np.degrees(np.max(2 * np.arccos(np.abs(np.sum(out[:, 0] * ref, -1)).clip(0, 1)))) < 0.1


@pytest.mark.parametrize("case", ["nan", "nobody", "empty"])
def test_bad_keypoints_are_clear_errors(predictor, case):
    kp = _keypoints(T=10)
    pts = kp.points.copy()
    if case == "nan":
        pts[3, 4, 0] = np.nan
    elif case == "nobody":
        pts[..., 2] = 0
    else:
        pts = pts[:0]
    with pytest.raises(InputError):
        predictor.predict(Keypoints2D(pts, 30.0, (640, 480), "clip.json"))


def test_missing_default_weights_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setattr(I, "DEFAULT_WEIGHTS", tmp_path / "none.pt")
    with pytest.raises(InputError, match="default weights"):
        I.load_predictor()


def test_procrustes_removes_similarity_transforms():
    rng = np.random.default_rng(1)
    target = rng.normal(size=(5, 17, 3))
    rot = Rotation.random(5, random_state=2).as_matrix()
    pred = 1.7 * np.einsum("nij,nkj->nki", rot, target) + rng.normal(size=(5, 1, 3))
    assert np.allclose(procrustes_align(pred, target), target, atol=1e-9)


def test_angular_speed_by_hand():
    q = Rotation.from_rotvec(np.array([[0, 0, 0], [0, 0.1, 0], [0, 0.3, 0]])).as_quat()[:, [3, 0, 1, 2]]
    assert np.allclose(angular_speed_deg(q[:, None]), np.degrees([[0.1], [0.2]]))


def test_evaluate_reports_all_metrics(predictor):
    report = evaluate(walking_library(2, 90, seed=4), predictor, seed=1)
    for metrics in (report.clean, report.noisy):
        values = metrics.__dict__
        assert all(np.isfinite(v) for v in values.values())
        assert metrics.pmpjpe_mm <= metrics.mpjpe_mm
        assert 0 <= metrics.contact_accuracy <= 1
    assert report.frames == 180 and report.clips == 2
    again = evaluate(walking_library(2, 90, seed=4), predictor, seed=1)
    assert again == report  # fixed cameras and noise: reproducible


def _mirror_outputs(out):
    bones, quats, depth, contacts = out
    return bones, quats[:, list(S.ROTATED_MIRROR)] * S.MIRROR_QUATERNION_SIGNS, depth, contacts[:, ::-1]


def test_rotated_mirror_pairs_left_and_right():
    names = [S.JOINT_NAMES[j] for j in S.ROTATED_JOINTS]
    for i, k in enumerate(S.ROTATED_MIRROR):
        a, b = names[i], names[k]
        assert a.replace("left", "right") == b or a.replace("right", "left") == b or a == b
    assert sorted(S.ROTATED_MIRROR) == list(range(S.NUM_ROTATED))


def test_average_with_an_exact_mirror_returns_the_direct_outputs():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, S.NUM_ROTATED, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    direct = (rng.random(10) + 0.5, q, rng.random(20) + 10, rng.random((20, 2)))
    # what a perfectly mirror-equivariant network would return for the mirrored clip, with
    # quaternion signs flipped at random (q and -q are one rotation)
    b, mq, d, c = _mirror_outputs(direct)
    mq = mq * np.where(rng.random((20, S.NUM_ROTATED, 1)) < 0.5, -1.0, 1.0)
    avg = I.average_with_mirrored(direct, (b, mq, d, c))
    for x, y in zip(avg, direct):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_flip_averaged_prediction_is_exactly_mirror_equivariant(predictor):
    kp = _keypoints(T=60)
    uv = C.pixels_to_normalised(kp.xy, kp.image_size, 800.0)
    conf = kp.confidence
    flipped = I.Predictor(predictor.net, flip_average=True, refine=None)
    out = flipped.predict_normalised(uv, conf)
    out_m = flipped.predict_normalised(uv[:, list(S.MIRROR)] * np.array([-1.0, 1.0]), conf[:, list(S.MIRROR)])
    b, q, d, c = _mirror_outputs(out_m)
    np.testing.assert_allclose(b, out[0], atol=1e-5)
    np.testing.assert_allclose(np.abs(np.sum(q * out[1], axis=-1)), 1.0, atol=1e-5)  # same rotations
    np.testing.assert_allclose(d, out[2], rtol=1e-5)
    np.testing.assert_allclose(c, out[3], atol=1e-5)
    # and it is not what the plain network gives (the random network is not symmetric)
    plain = I.Predictor(predictor.net, flip_average=False, refine=None).predict_normalised(uv, conf)
    assert not np.allclose(plain[1], out[1], atol=1e-3)


def test_virtual_camera_turns_an_off_centre_performer_back(predictor):
    """With `rectify`, keypoints of a performer seen off-centre give the motion of the same
    performer seen on the optical axis, turned by the camera's turn (exactly: the network only
    sees the virtual camera), and the gravity estimate turns with it."""
    from model.gravity import GravityConfig, GravityNet

    rng = np.random.default_rng(3)
    size, focal = (1920, 1080), 1000.0
    uv = 0.01 * rng.standard_normal((30, 17, 2)) + np.linspace(-0.15, 0.15, 17)[None, :, None] * [0.3, 1.0]
    uv -= np.median(uv[:, 0], axis=0)  # the root on the optical axis
    turn = C.look_at_matrix(np.array([0.3, -0.12, -1.0]))
    moved = C.rotate_normalised(uv, turn)

    def keypoints(u):
        px = C.normalised_to_pixels(u, size, focal)
        return Keypoints2D(np.concatenate([px, np.ones((30, 17, 1))], axis=-1), 30.0, size)

    torch.manual_seed(1)
    pred = I.Predictor(predictor.net, refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))))
    pred.rectify = True
    centred = pred.predict(keypoints(uv), focal_px=focal)
    g_centred = pred.last_gravity.up
    off = pred.predict(keypoints(moved), focal_px=focal)
    np.testing.assert_allclose(off.positions(), centred.positions() @ turn.T, atol=1e-3)  # 1 mm (float32)
    # 5e-4 = 0.03 degrees: float32 rounding of the two views, each read directly and mirrored
    np.testing.assert_allclose(pred.last_gravity.up, turn @ g_centred, atol=5e-4)
    pred.rectify = False  # the default: the network reads the off-centre keypoints as they are
    plain = pred.predict(keypoints(moved), focal_px=focal)
    assert np.abs(plain.positions() - off.positions()).max() > 1e-3


def test_roll_levelling_turn_by_hand():
    """A camera rolled by 20 degrees (`camera.pitch_roll_deg`'s convention) at a pitch of 30:
    the levelling turn is the 20-degree turn about the optical axis that takes the roll out
    and keeps the pitch; an up with no sideways part needs no turn."""
    p, r = np.radians(30.0), np.radians(20.0)
    up = np.array([-np.cos(p) * np.sin(r), np.cos(p) * np.cos(r), np.sin(p)])
    turn = C.roll_levelling_turn(up)
    np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(turn[:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # about the optical axis
    np.testing.assert_allclose(turn.T @ up, [0.0, np.cos(p), np.sin(p)], atol=1e-12)
    np.testing.assert_allclose(np.degrees(np.arccos(turn[0, 0])), 20.0, atol=1e-9)
    np.testing.assert_allclose(C.roll_levelling_turn(np.array([0.0, 0.8, 0.6])), np.eye(3))
    # keeping 8 degrees: a 20-degree roll is turned by 12 and leaves 8; a 5-degree one stays
    kept = C.roll_levelling_turn(up, keep_deg=8.0)
    np.testing.assert_allclose(C.pitch_roll_deg(kept.T @ up), (30.0, 8.0), atol=1e-9)
    r5 = np.radians(-5.0)
    small = np.array([-np.cos(p) * np.sin(r5), np.cos(p) * np.cos(r5), np.sin(p)])
    np.testing.assert_allclose(C.roll_levelling_turn(small, keep_deg=8.0), np.eye(3))


def test_levelled_roll_reads_a_rolled_view_as_the_level_one(predictor, monkeypatch):
    """With `level_roll`, keypoints from a camera rolled by 25 degrees give the motion of the
    same camera without the roll, turned by the roll (the network sees the same keypoints),
    when the gravity estimate reports that roll; without it the network reads the rolled view."""
    from model.gravity import GravityConfig, GravityEstimate, GravityNet

    rng = np.random.default_rng(4)
    size, focal = (1920, 1080), 1000.0
    uv = 0.01 * rng.standard_normal((30, 17, 2)) + np.linspace(-0.15, 0.15, 17)[None, :, None] * [0.3, 1.0]
    p, r = np.radians(35.0), np.radians(25.0)
    level_up = np.array([0.0, np.cos(p), np.sin(p)])
    roll = Rotation.from_euler("z", 25.0, degrees=True).as_matrix()  # camera-frame points of the rolled camera
    rolled_up = roll @ level_up
    np.testing.assert_allclose(C.pitch_roll_deg(rolled_up), (35.0, 25.0), atol=1e-9)
    rolled = C.rotate_normalised(uv, roll)

    def keypoints(u):
        px = C.normalised_to_pixels(u, size, focal)
        return Keypoints2D(np.concatenate([px, np.ones((30, 17, 1))], axis=-1), 30.0, size)

    pred = I.Predictor(predictor.net, refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))))
    pred.level_roll, pred.level_roll_keep_deg = True, 0.0
    monkeypatch.setattr(I, "estimate_gravity", lambda *a, **k: GravityEstimate.from_up(level_up))
    level = pred.predict(keypoints(uv), focal_px=focal)
    monkeypatch.setattr(I, "estimate_gravity", lambda *a, **k: GravityEstimate.from_up(rolled_up))
    from_rolled = pred.predict(keypoints(rolled), focal_px=focal)
    np.testing.assert_allclose(from_rolled.positions(), level.positions() @ roll.T, atol=1e-3)  # 1 mm
    pred.level_roll = False
    plain = pred.predict(keypoints(rolled), focal_px=focal)
    assert np.abs(plain.positions() - from_rolled.positions()).max() > 1e-3


def test_folding_batch_norm_keeps_the_network_function():
    """Folded into the convolutions, BatchNorm with non-trivial statistics gives the same outputs
    (float rounding only), leaves no BatchNorm behind, and is refused in training mode."""
    from model.network import fold_batch_norm

    torch.manual_seed(1)
    net = MotioNet(NetworkConfig(channels=16, stages=3, dilation_growth=2))
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.3, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    with pytest.raises(ValueError):
        fold_batch_norm(net)
    net.eval()
    uv, conf = torch.randn(2, 40, 17, 2) * 0.2, torch.rand(2, 40, 17)
    with torch.no_grad():
        before = net(uv, conf)
        after = fold_batch_norm(net)(uv, conf)
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in net.modules())
    for a, b in zip(before, after):
        assert float((a - b).abs().max()) < 1e-4 * max(1.0, float(a.abs().max()))
