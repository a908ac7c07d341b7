"""The test-time fit to the 2D keypoints (model.refine), against known geometry: clips projected
through an exact pinhole (focal 1), whose true 3D the fit must get closer to from a perturbed
start."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model import camera as C
from model import inference as I
from model import kinematics as K
from model import quaternion as Q
from model import refine as R
from model import skeleton as S
from model.network import MotioNet, NetworkConfig
from model.sampler import Sampler, SamplerConfig
from model.synthetic import walking_library


def _truth(frames: int = 90, seed: int = 0):
    """One clean clip seen by an exact pinhole camera (no focal error): the Batch, squeezed."""
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0,
                        camera=C.CameraRanges(focal_scale=(1.0, 1.0), depth=(14.0, 20.0)))
    lib = walking_library(1, frames, seed=seed)
    b = Sampler(lib, cfg, seed=seed).sample_clip(lib.clips[0], clean=True)
    return {k: getattr(b, k)[0].numpy().astype(np.float64) for k in ("uv", "confidence", "bones", "quats", "positions", "depth")}


def _perturb(t, seed: int = 1, angle: float = 0.2, bone_spread: float = 0.12, depth_factor: float = 1.1):
    """Smoothly wrong rotations, wrong bone proportions and a wrong depth, like a network's."""
    rng = np.random.default_rng(seed)
    T = t["quats"].shape[0]
    slow = np.cumsum(rng.normal(size=(T, S.NUM_ROTATED, 3)), axis=0)
    slow = slow - slow.mean(axis=0)
    offset = rng.normal(size=(1, S.NUM_ROTATED, 3)) + 0.2 * slow / np.sqrt(T)
    offset *= angle / np.linalg.norm(offset, axis=-1, keepdims=True).mean()
    quats = Q.np_qmul(t["quats"], Q.from_scipy(Rotation.from_rotvec(offset.reshape(-1, 3)), (T, S.NUM_ROTATED)))
    bones = t["bones"] * np.exp(rng.uniform(-bone_spread, bone_spread, size=S.NUM_BONES))
    return bones, quats, t["depth"] * depth_factor


def _joint_error(t, bones, quats) -> float:
    """Mean root-relative joint error (skeleton units) with the stature rescaled to the truth."""
    ratio = S.stature(t["bones"]) / S.stature(bones)
    joints = K.np_forward_kinematics(bones * ratio, K.expand_rotations(torch.tensor(quats)).numpy())
    return float(np.linalg.norm(joints - t["positions"], axis=-1).mean())


def _refine(t, bones, quats, depth, **kw):
    return R.refine_to_keypoints(bones, quats, depth, t["uv"], t["confidence"], **kw)


def test_rotation_vector_matches_scipy_and_is_differentiable_at_zero():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(size=(50, 3)), 1e-6 * rng.normal(size=(5, 3)), np.zeros((1, 3))])
    q = R.quat_from_rotation_vector(torch.tensor(v)).numpy()
    ref = Q.from_scipy(Rotation.from_rotvec(v), (len(v),))
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=-1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    zero = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    R.quat_from_rotation_vector(zero)[..., 1:].sum().backward()
    np.testing.assert_allclose(zero.grad.numpy(), 0.5)  # d(sin(|v|/2) v/|v|)/dv = I/2 at 0


def test_the_truth_projects_onto_its_own_keypoints_and_stays_put():
    t = _truth()
    fit = _refine(t, t["bones"], t["quats"], t["depth"])
    assert fit.reprojection_before < 1e-5  # the geometry is consistent: an exact pinhole
    assert _joint_error(t, fit.bones, fit.quats) < 0.01  # < 1/700 of the stature
    np.testing.assert_allclose(fit.depth, t["depth"], rtol=1e-3)


def test_fit_recovers_known_geometry_from_a_perturbed_start():
    t = _truth()
    bones, quats, depth = _perturb(t)
    start = _joint_error(t, bones, quats)
    fit = _refine(t, bones, quats, depth)
    assert fit.reprojection_after < 0.2 * fit.reprojection_before
    assert _joint_error(t, fit.bones, fit.quats) < 0.5 * start
    # the proportions move toward the true ones (compared scale-free)
    def shape(b):
        return np.log(b) - np.log(b).mean()
    assert np.abs(shape(fit.bones) - shape(t["bones"])).mean() < 0.6 * np.abs(shape(bones) - shape(t["bones"])).mean()
    # and stature's scale is the network's: the geometric mean of the bones is kept
    assert np.exp(np.log(fit.bones).mean()) == pytest.approx(np.exp(np.log(bones).mean()), rel=1e-5)
    np.testing.assert_allclose(np.linalg.norm(fit.quats, axis=-1), 1.0, atol=1e-6)


def test_missing_joints_do_not_pull():
    t = _truth(60)
    bones, quats, depth = _perturb(t)
    conf = t["confidence"].copy()
    conf[:, S.JOINT_INDEX["left_wrist"]] = 0.0
    uv_a, uv_b = t["uv"].copy(), t["uv"].copy()
    uv_a[:, S.JOINT_INDEX["left_wrist"]] = 0.0
    uv_b[:, S.JOINT_INDEX["left_wrist"]] = 5.0  # far off: would drag the arm if it counted
    fit_a = R.refine_to_keypoints(bones, quats, depth, uv_a, conf)
    fit_b = R.refine_to_keypoints(bones, quats, depth, uv_b, conf)
    np.testing.assert_allclose(fit_a.quats, fit_b.quats, atol=1e-6)
    np.testing.assert_allclose(fit_a.bones, fit_b.bones, atol=1e-6)


def test_long_clips_are_fitted_in_windows_with_one_skeleton(monkeypatch):
    t = _truth(200)
    bones, quats, depth = _perturb(t)
    start = _joint_error(t, bones, quats)
    whole = _refine(t, bones, quats, depth)
    monkeypatch.setattr(R, "FIT_WINDOW", 64)
    monkeypatch.setattr(R, "WINDOW_MARGIN", 16)
    calls = []
    windowed = _refine(t, bones, quats, depth, progress=lambda d, n: calls.append((d, n)))
    assert calls[-1] == (5 * 100, 5 * 100)  # a skeleton pass and 4 windows of 100 iterations
    assert _joint_error(t, windowed.bones, windowed.quats) < 0.5 * start
    assert _joint_error(t, windowed.bones, windowed.quats) < 1.5 * _joint_error(t, whole.bones, whole.quats)
    assert windowed.bones.shape == (S.NUM_BONES,)


def test_no_iterations_or_no_keypoints_return_the_input():
    t = _truth(30)
    bones, quats, depth = _perturb(t)
    for fit in (_refine(t, bones, quats, depth, config=R.RefineConfig(iterations=0)),
                R.refine_to_keypoints(bones, quats, depth, t["uv"], np.zeros_like(t["confidence"]))):
        np.testing.assert_array_equal(fit.quats, quats)
        np.testing.assert_array_equal(fit.bones, bones)
        assert fit.reprojection_after == fit.reprojection_before


def test_predictor_fits_its_output_unless_told_not_to():
    torch.manual_seed(0)
    net = MotioNet(NetworkConfig(channels=16, stages=2)).eval()
    t = _truth(60)
    raw = I.Predictor(net, refine=None)
    out_raw = raw.predict_normalised(t["uv"], t["confidence"])
    assert raw.last_refinement is None
    fitted = I.Predictor(net, refine=R.RefineConfig(iterations=50))
    seen = []
    out = fitted.predict_normalised(t["uv"], t["confidence"], progress=lambda d, n: seen.append((d, n)))
    fit = fitted.last_refinement
    assert fit is not None and fit.reprojection_after < 0.5 * fit.reprojection_before
    np.testing.assert_array_equal(out[1], fit.quats)
    np.testing.assert_array_equal(out[3], out_raw[3])  # contacts are the network's
    assert seen[-1] == (1 + 50, 1 + 50)  # one network window, then the fit's iterations


def test_own_adam_matches_torch_optim_adam():
    rng = np.random.default_rng(5)
    start = [torch.tensor(rng.normal(size=s)) for s in ((7, 3), (4,))]
    ours = [x.clone().requires_grad_(True) for x in start]
    ref = [x.clone().requires_grad_(True) for x in start]
    opt_ours, opt_ref = R._Adam(ours, lr=0.05), torch.optim.Adam(ref, lr=0.05)
    target = [torch.tensor(rng.normal(size=x.shape)) for x in start]
    for _ in range(25):
        for params in (ours, ref):
            sum(((p - t) ** 4).sum() for p, t in zip(params, target)).backward()
        opt_ours.step()
        opt_ref.step()
        opt_ref.zero_grad()
    for a, b in zip(ours, ref):
        np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), rtol=1e-10, atol=1e-12)
    assert not np.allclose(ours[0].detach().numpy(), start[0].numpy())  # it did move


def test_evaluate_cli_reports_the_fit_and_it_lowers_the_error(tmp_path, capsys):
    """`motionet evaluate --json` on synthetic walking mocap, shipped weights: with the fit
    (default) and with --no-refine; the fit gives a lower joint and bone error."""
    import json

    from motionet_cli.app import main
    from test_train_distributed import write_tiny_mocap

    data = tmp_path / "mocap"
    write_tiny_mocap(data, clips=2, frames=60)
    reports = {}
    for flag in ("--refine", "--no-refine"):
        assert main(["evaluate", str(data), "--json", "--threads", "1", flag]) == 0
        reports[flag] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert reports["--refine"]["refined"] is True and reports["--no-refine"]["refined"] is False
    for kind in ("clean", "noisy"):
        fit, raw = reports["--refine"][kind], reports["--no-refine"][kind]
        assert fit["mpjpe_mm"] < raw["mpjpe_mm"]
        assert fit["contact_accuracy"] == raw["contact_accuracy"]  # contacts are the network's


def test_short_clips_move_the_bone_proportions_less():
    """short_clip_frames = N makes the bone prior N / T times stronger on a T-frame clip (T < N):
    a 30-frame clip's proportions move less than without it, and a clip of N frames or more is
    fitted exactly as before."""
    def proportion_change(t, config):
        bones, quats, depth = _perturb(t)
        fitted = _refine(t, bones, quats, depth, config=config).bones
        change = np.log(fitted / bones)
        return float(np.abs(change - change.mean()).mean())

    short = _truth(frames=30)
    prior = 3e-4  # fixed here: the mechanism, not the shipped default, is under test
    plain = proportion_change(short, R.RefineConfig(iterations=60, bone_prior=prior))
    held = proportion_change(short, R.RefineConfig(iterations=60, bone_prior=prior, short_clip_frames=300))
    assert 0.0 < held < 0.7 * plain
    long = _truth(frames=60)
    bones, quats, depth = _perturb(long)
    a = _refine(long, bones, quats, depth, config=R.RefineConfig(iterations=30))
    b = _refine(long, bones, quats, depth, config=R.RefineConfig(iterations=30, short_clip_frames=60))
    np.testing.assert_array_equal(a.bones, b.bones)
    np.testing.assert_array_equal(a.quats, b.quats)


def test_short_clip_bench_cuts_seeded_non_overlapping_pieces_of_the_chosen_subjects():
    import dataclasses
    import importlib.util
    import sys
    from pathlib import Path

    from model.library import MotionLibrary

    bench = Path(__file__).resolve().parents[1] / "bench"
    sys.path.insert(0, str(bench))
    spec = importlib.util.spec_from_file_location("short_clip_fit", bench / "short_clip_fit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    walks = walking_library(clips=3, frames=100, seed=0).clips
    lib = MotionLibrary(tuple(dataclasses.replace(c, subject=s) for c, s in zip(walks, ("02", "bk", "07"))))
    part = module.segments(lib, ["02", "bk"], 36, count=5, seed=0)
    again = module.segments(lib, ["02", "bk"], 36, count=5, seed=0)
    assert [c.name for c in part.clips] == [c.name for c in again.clips]
    assert len(part.clips) == 4  # two whole 36-frame pieces in each 100-frame clip of 02 and bk
    for piece in part.clips:
        name, start = piece.name.split("@")
        source = next(c for c in lib.clips if c.name == name)
        assert source.subject in ("02", "bk") and piece.num_frames == 36
        np.testing.assert_array_equal(piece.rotations, source.rotations[int(start):int(start) + 36])
        np.testing.assert_array_equal(piece.contacts, source.contacts[int(start):int(start) + 36])
