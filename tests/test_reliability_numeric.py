"""Numerical safety: the network, forward kinematics and the predictor on degenerate input
(every joint at one point, one frame, all confidences zero, huge or tiny coordinates, extreme
frame rates, focal lengths and image sizes) never emit NaN/Inf or non-unit quaternions; the
predictor either returns a finite Motion or raises a clean `InputError`; and a non-finite
Motion never reaches a file (exporters and the pipeline check it first).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from test_cli_fakes import BONES, FakePredictor, fake_keypoints, install_fake_predictor, write_openpose_folder
from test_reliability_support import FUZZ, time_limit

from model.keypoints import Keypoints2D
from model import kinematics as K
from model import quaternion as Q
from model import skeleton as S
from model.errors import InputError
from model.inference import Predictor
from model.motion import Motion
from model.network import MotioNet, NetworkConfig

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def net() -> MotioNet:
    torch.manual_seed(0)
    return MotioNet(NetworkConfig(channels=16, stages=1, skeleton_layers=1, disc_channels=8)).eval()


@pytest.fixture(scope="module")
def tight_net() -> MotioNet:
    """Feature statistics as tight as training can make them (std clamped at 1e-3): every
    input deviation is amplified 1000x, the worst case for overflow."""
    torch.manual_seed(1)
    n = MotioNet(NetworkConfig(channels=16, stages=1, skeleton_layers=1, disc_channels=8)).eval()
    with torch.no_grad():
        n.norm.std.fill_(1e-3)
    return n


def assert_network_outputs_sane(bones, quats, depth, logits, B: int, T: int) -> None:
    assert bones.shape == (B, 10) and quats.shape == (B, T, 12, 4) and depth.shape == (B, T) and logits.shape == (B, T, 2)
    for name, t in (("bones", bones), ("quats", quats), ("depth", depth), ("logits", logits)):
        assert torch.isfinite(t).all(), f"{name} is not finite"
    assert (bones > 0).all() and (depth > 0).all()
    assert torch.allclose(quats.norm(dim=-1), torch.ones(B, T, 12), atol=1e-5), "non-unit quaternion"


degenerate_kind = st.sampled_from(["one point", "random", "one joint far", "all missing", "some missing", "zeros"])


@FUZZ
@given(kind=degenerate_kind, T=st.integers(1, 12), exponent=st.integers(-8, 6), tight=st.booleans(),
       seed=st.integers(0, 2**16))
def test_network_never_emits_nan_on_degenerate_input(net, tight_net, kind, T, exponent, tight, seed):
    """Normalised coordinates up to 1e6 (the predictor drops anything beyond 100, see below)."""
    g = torch.Generator().manual_seed(seed)
    scale = 10.0**exponent
    uv = torch.randn(1, T, 17, 2, generator=g) * scale
    conf = torch.rand(1, T, 17, generator=g)
    if kind == "one point":
        uv = uv[:, :, :1].expand(1, T, 17, 2).clone()
    elif kind == "one joint far":
        uv[:, :, 5] = scale * 1e3 if exponent <= 3 else 1e6
    elif kind == "all missing":
        conf.zero_()
    elif kind == "some missing":
        conf = conf * (torch.rand(1, T, 17, generator=g) > 0.5)
    elif kind == "zeros":
        uv.zero_()
    with time_limit(10), torch.no_grad():
        out = (tight_net if tight else net)(uv, conf)
    assert_network_outputs_sane(*out, B=1, T=T)


def test_network_single_frame_and_batch_of_identical_points(net):
    uv = torch.full((3, 1, 17, 2), 0.25)
    conf = torch.ones(3, 1, 17)
    with torch.no_grad():
        bones, quats, depth, logits = net(uv, conf)
    assert_network_outputs_sane(bones, quats, depth, logits, B=3, T=1)
    # Identical inputs give the same outputs (no batch statistics in eval mode; batched
    # kernels may round differently per element, hence a tolerance).
    assert torch.allclose(bones[0], bones[1], atol=1e-6) and torch.allclose(quats[0], quats[2], atol=1e-6)


# ------------------------------------------------------------------------------------- FK


unit_quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(np.array).filter(lambda q: np.linalg.norm(q) > 1e-3)


@FUZZ
@given(T=st.integers(1, 4), bone_scale=st.sampled_from([0.0, 1e-9, 1.0, 1e3, 1e6]),
       root_scale=st.sampled_from([0.0, 1.0, 1e6]), seed=st.integers(0, 2**16),
       special=st.sampled_from(["random", "identity", "half turns", "antipodal"]))
def test_forward_kinematics_is_finite_and_matches_numpy(T, bone_scale, root_scale, seed, special):
    rng = np.random.default_rng(seed)
    bones = BONES * bone_scale
    if special == "identity":
        q = Q.np_qidentity((T, 17))
    elif special == "half turns":  # 180 degree rotations about random axes: w = 0
        axis = rng.normal(size=(T, 17, 3))
        q = np.concatenate([np.zeros((T, 17, 1)), axis / np.linalg.norm(axis, axis=-1, keepdims=True)], -1)
    else:
        q = rng.normal(size=(T, 17, 4))
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        if special == "antipodal":
            q[:, ::2] *= -1  # -q is the same rotation
    root = rng.normal(size=(T, 3)) * root_scale
    pos_t = K.forward_kinematics(torch.tensor(bones), torch.tensor(q), torch.tensor(root)).numpy()
    pos_n = K.np_forward_kinematics(bones, q, root)
    assert np.all(np.isfinite(pos_t)) and np.all(np.isfinite(pos_n))
    np.testing.assert_allclose(pos_t, pos_n, rtol=1e-9, atol=1e-9 * max(1.0, bone_scale, root_scale))
    # Bone lengths survive any rotation (known geometry): |child - parent| = T-pose offset length.
    offsets = np.linalg.norm(S.tpose_offsets(bones), axis=-1)
    for j in range(1, 17):
        lengths = np.linalg.norm(pos_n[:, j] - pos_n[:, S.PARENTS[j]], axis=-1)
        np.testing.assert_allclose(lengths, offsets[j], rtol=1e-9, atol=1e-9 * max(1.0, root_scale))
    if bone_scale == 0.0:
        np.testing.assert_array_equal(pos_n, np.repeat(root[:, None], 17, axis=1))
    if special == "identity":
        np.testing.assert_allclose(pos_n, S.tpose_positions(bones)[None] + root[:, None], atol=1e-9 * max(1, root_scale))


# ------------------------------------------------------------------------------- predictor


@pytest.fixture(scope="module")
def predictor(net) -> Predictor:
    return Predictor(net, source="tiny random network")


def keypoints(kind: str, T: int, magnitude: float, image_size, fps: float, seed: int) -> Keypoints2D:
    rng = np.random.default_rng(seed)
    base = fake_keypoints(T, fps=30.0, size=(640, 480)).points.copy()
    if kind == "one point":
        base[..., :2] = magnitude
    elif kind == "huge":
        base[..., :2] *= magnitude
    elif kind == "one joint huge":
        base[:, 3, :2] = magnitude
    elif kind == "negative":
        base[..., :2] = -magnitude
    elif kind == "all missing":
        base[..., 2] = 0.0
    elif kind == "random":
        base[..., :2] = rng.normal(size=(T, 17, 2)) * magnitude
        base[..., 2] = rng.uniform(0, 1, size=(T, 17)) * (rng.uniform(size=(T, 17)) > 0.3)
    return Keypoints2D(points=base, fps=fps, image_size=image_size, source="degenerate keypoints")


@FUZZ
@given(kind=st.sampled_from(["one point", "huge", "one joint huge", "negative", "all missing", "random"]),
       T=st.integers(1, 10), magnitude=st.sampled_from([0.0, 1.0, 300.0, 1e4, 1e8, 1e30, 1e300]),
       image_size=st.sampled_from([(1, 1), (16, 16), (640, 480), (10**6, 10**6), (10**300, 10**300)]),
       fps=st.sampled_from([1e-7, 0.5, 24.0, 30.0, 1000.0, 1e9, math.inf]),
       focal=st.sampled_from([None, 1e-300, 1e-3, 800.0, 1e300]), seed=st.integers(0, 100))
def test_predictor_gives_finite_motion_or_input_error(predictor, kind, T, magnitude, image_size, fps, focal, seed):
    kp = keypoints(kind, T, magnitude, image_size, fps, seed)
    with time_limit(20):
        try:
            motion = predictor.predict(kp, focal_px=focal, height_m=1.7)
        except InputError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("degenerate keypoints: ")
            return
    motion.check_finite()  # NaN/Inf or non-unit quaternions raise
    assert motion.num_frames == T and motion.fps == fps
    assert S.stature(motion.bones) == pytest.approx(1.7)
    np.testing.assert_allclose(np.linalg.norm(motion.rotations, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.isfinite(motion.positions()))


@pytest.mark.parametrize("kind, fps, focal, size, message", [
    ("all missing", 30.0, None, (640, 480), "no person"),
    ("huge", 30.0, None, (640, 480), "focal lengths off the image centre"),
    ("one point", 1e-7, None, (640, 480), "check the frame rate"),
    ("one point", math.inf, None, (640, 480), "check the frame rate"),
    ("one point", 30.0, None, (0, 0), "focal length must be a positive"),
])
def test_predictor_refuses_unusable_keypoints_with_a_reason(predictor, kind, fps, focal, size, message):
    kp = keypoints(kind, 5, 1e30 if kind == "huge" else 10.0, size, fps, 0)
    with pytest.raises(InputError, match=message):
        predictor.predict(kp, focal_px=focal)


def test_one_wild_joint_is_dropped_not_fatal(predictor):
    """A detector glitch (one joint 1e30 px away in one frame) makes that joint missing; the
    clip still gives a finite motion, and the same motion as with that joint marked missing."""
    kp = fake_keypoints(6)
    wild = kp.points.copy()
    wild[2, 7, :2] = 1e30
    missing = kp.points.copy()
    missing[2, 7] = 0.0
    a = predictor.predict(Keypoints2D(wild, 30.0, kp.image_size, "wild"))
    b = predictor.predict(Keypoints2D(missing, 30.0, kp.image_size, "missing"))
    a.check_finite()
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.root_positions, b.root_positions)


# ------------------------------------------------------------------ outputs checked before writing


def _nan_motion(T: int = 4) -> Motion:
    rot = Q.np_qidentity((T, 17))
    rot[1, 3] = np.nan
    return Motion(bones=BONES.copy(), rotations=rot, root_positions=np.zeros((T, 3)), contacts=np.zeros((T, 2)), fps=30.0)


@pytest.mark.parametrize("suffix", [".bvh", ".glb", ".npz"])
def test_exporters_refuse_non_finite_motion_and_write_nothing(tmp_path, suffix):
    from motionet_cli.export import export_motion

    target = tmp_path / f"out{suffix}"
    with pytest.raises((InputError, ValueError)):
        export_motion(_nan_motion(), target)
    assert list(tmp_path.iterdir()) == []


def test_non_unit_quaternions_are_caught_by_check_finite():
    m = _nan_motion()
    rot = Q.np_qidentity((4, 17)) * 1.01
    with pytest.raises(ValueError, match="unit"):
        m.with_(rotations=rot).check_finite()


def test_pipeline_stops_a_nan_motion_before_any_file(tmp_path, capsys, monkeypatch):
    """A network that returns NaN: one line, exit 1 (not the user's fault), no output at all."""
    from motionet_cli.app import main

    class NanPredictor(FakePredictor):
        def predict(self, kp, focal_px=None, height_m=1.75, progress=None, estimate_up=True, camera_tilt=None,
                scene_lines=None, pitch_from_lines=False, focal_from_scene=False):
            m = super().predict(kp, focal_px, height_m, progress)
            root = m.root_positions.copy()
            root[0, 0] = np.nan
            return m.with_(root_positions=root)

    install_fake_predictor(monkeypatch, NanPredictor())
    folder = write_openpose_folder(tmp_path / "kp", 5)
    code = main(["keypoints", str(folder), "-o", str(tmp_path / "a.bvh"), "-o", str(tmp_path / "a.npz"), "--fps", "30", "-q"])
    err = capsys.readouterr().err
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "NaN" in lines[0] and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kp"]
