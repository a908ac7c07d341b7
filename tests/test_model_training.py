"""Network, shared preprocessing, sampler geometry, losses, training, checkpoints and resume,
on small procedural data (no mocap files needed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model import checkpoint as CK
from model import kinematics as K
from model import quaternion as Q
from model import skeleton as S
from model.errors import InputError
from model.network import MotioNet, NetworkConfig, RotationDiscriminator
from model.preprocess import NUM_FEATURES, fill_missing_root, make_features
from model.sampler import Sampler, SamplerConfig, mean_bone_length
from model.synthetic import walking_library
from model.train import SilentReporter, Trainer, TrainConfig

SMALL = dict(channels=32, stages=1, batch_size=4, steps_per_epoch=3, checkpoint_every=2, val_every=1)


class CtrlCAtStep3(SilentReporter):
    """A reporter standing in for a user pressing Ctrl-C mid-run: fit() must save, then re-raise."""

    def step(self, step, losses, fps):
        if step == 3:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def library():
    return walking_library(3, 240, seed=1)


def test_fill_missing_root_by_hand():
    root = torch.tensor([[[0.0, 0], [1, 1], [2, 2], [3, 3], [4, 4]]])
    valid = torch.tensor([[False, True, False, False, True]])
    filled = fill_missing_root(root, valid)
    assert filled[0].tolist() == [[1, 1], [1, 1], [1, 1], [1, 1], [4, 4]]
    assert torch.equal(fill_missing_root(root, torch.zeros(1, 5, dtype=torch.bool)), torch.zeros(1, 5, 2))


def test_features_are_root_relative_with_velocity_and_confidence():
    uv = torch.zeros(1, 2, 17, 2)
    uv[0, :, :, 0] = torch.arange(17).float()  # joint j at x = j
    uv[0, 1] += 0.5  # everything moves by 0.5 in frame 1
    conf = torch.ones(1, 2, 17)
    conf[0, 0, 5] = 0
    f = make_features(uv, conf, version=1)
    assert f.shape == (1, NUM_FEATURES[1], 2)
    rel = f[0, :32].T.reshape(2, 16, 2)
    assert torch.allclose(rel[1, :, 0], torch.arange(1, 17).float())
    assert rel[0, 4].tolist() == [0.0, 0.0]  # joint 5 missing in frame 0
    assert f[0, 32:34, 1].tolist() == [5.0, 5.0]  # velocity 0.5 * VELOCITY_SCALE
    assert f[0, 34 + 5, 0] == 0 and f[0, 34 + 5, 1] == 1


def test_version2_features_do_not_change_with_distance():
    torch.manual_seed(0)
    uv = torch.randn(1, 30, 17, 2) * 0.05 + 0.1
    conf = torch.ones(1, 30, 17)
    conf[0, 3, 7] = 0
    near, far = make_features(uv, conf), make_features(uv * 0.25, conf)
    assert near.shape == (1, NUM_FEATURES[2], 30)
    # pose and velocity features are scale-free; only the log-scale channel moves, by log(4)
    assert torch.allclose(near[0, :34], far[0, :34], atol=1e-5)
    assert torch.allclose(near[0, 34] - far[0, 34], torch.full((30,), float(np.log(4.0))), atol=1e-5)
    # the scale is the median RMS distance of present joints from the root
    rel = (uv[0, :, 1:] - uv[0, :, :1])
    rms = torch.sqrt((rel**2 * conf[0, :, 1:, None]).sum((1, 2)) / conf[0, :, 1:].sum(1))
    assert torch.allclose(near[0, 34], torch.log(rms.median()).expand(30), atol=1e-5)


@pytest.mark.parametrize("dilation", [1, 3])
def test_network_shapes_and_invariants(dilation):
    net = MotioNet(NetworkConfig(channels=32, stages=2, dilation_growth=dilation)).eval()
    uv = torch.randn(2, 50, 17, 2) * 0.1
    conf = torch.rand(2, 50, 17)
    bones, quats, depth, logits = net(uv, conf)
    assert bones.shape == (2, 10) and quats.shape == (2, 50, 12, 4)
    assert depth.shape == (2, 50) and logits.shape == (2, 50, 2)
    assert torch.allclose(quats.norm(dim=-1), torch.ones(2, 50, 12), atol=1e-5)
    assert torch.all(depth > 0) and torch.all(bones > 0)
    # E_S output is normalised to mean bone length 1
    assert np.allclose(mean_bone_length(bones.detach().numpy()), 1.0, atol=1e-5)
    # E_Q's output at a frame depends only on frames within its receptive field (what windowed
    # inference relies on): changing frame 0 leaves frames beyond the field untouched
    from model.network import receptive_field
    x = net.encode(uv, conf)
    x2 = x.clone()
    x2[:, :, 0] += 1.0
    q1 = net.rotation(x, bones)[0]
    q2 = net.rotation(x2, bones)[0]
    half = receptive_field(net.config) // 2
    assert half == 2 * (1 + dilation)  # k=5 branches reach 2 frames, then 2 * dilation
    assert not torch.allclose(q1[:, :half], q2[:, :half])
    assert torch.equal(q1[:, half + 1 :], q2[:, half + 1 :])
    assert not any(isinstance(m, torch.nn.AdaptiveAvgPool1d) for m in net.modules())


def test_discriminator_ignores_quaternion_sign():
    d = RotationDiscriminator(NetworkConfig(disc_channels=4))
    q = Q.qnormalize(torch.randn(1, 20, 12, 4))
    flipped = q * torch.where(torch.rand(1, 20, 12, 1) > 0.5, -1.0, 1.0)
    assert torch.allclose(d(q), d(flipped), atol=1e-6)


def test_sampler_geometry_is_consistent(library):
    from model.camera import CameraRanges

    exact = SamplerConfig(camera=CameraRanges(focal_scale=(1.0, 1.0)))
    b = Sampler(library, exact, seed=3).sample(6, frames=40, clean=True)
    # rotations (root in camera frame) + root reproduce the camera-frame joints
    cam = K.forward_kinematics(b.bones, K.expand_rotations(b.quats), b.root)
    assert torch.allclose(cam - cam[:, :, :1], b.positions, atol=1e-4)
    # clean 2D is the pinhole projection of those joints (focal scale folded into depth)
    uv = cam[..., :2] / (-cam[..., 2:3])
    assert torch.allclose(uv, b.uv, atol=1e-4)
    assert torch.all(b.confidence == 1)
    assert np.allclose(mean_bone_length(b.bones.numpy()), 1.0, atol=1e-5)
    assert torch.allclose(b.depth, -b.root[..., 2])
    # with a wrong assumed focal length the root still projects where the 2D root is
    sampler = Sampler(library, SamplerConfig(), seed=3)
    f = sampler.sample(6, frames=40, clean=True)
    assert torch.allclose(f.root[..., :2] / f.depth[..., None], f.uv[:, :, 0], atol=1e-5)
    # noisy samples: missing joints have zero coordinates and zero confidence
    n = sampler.sample(6, frames=40, clean=False)
    missing = n.confidence == 0
    assert torch.all(n.uv[missing] == 0)


class _RecordingSampler(Sampler):
    """A Sampler that notes which clip each sample came from."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.picked: list[str] = []

    def _pick(self, frames, pool=None):
        clip, start = super()._pick(frames, pool)
        self.picked.append(clip.name)
        return clip, start


def _batches_by_clip(config: SamplerConfig, batches: int = 400) -> list[tuple[int, set[str]]]:
    """(window length, names of the clips drawn) per batch, from one 300-frame clip and three
    40-frame clips (so the short ones hold 120 / 420 of the frames)."""
    from model.library import MotionLibrary
    from model.synthetic import walking_clip

    clips = [walking_clip(300, name="long")] + [walking_clip(40, name=f"short{i}") for i in range(3)]
    sampler = _RecordingSampler(MotionLibrary(tuple(clips)), config, seed=7)
    out = []
    for _ in range(batches):
        sampler.picked.clear()
        sampler.sample(4, clean=True)
        out.append((sampler.last_frames, set(sampler.picked)))
    return out


def test_clips_shorter_than_the_window_get_their_share_of_batches():
    # Without balancing, a 40-frame clip never fits a 60..200-frame window.
    old = _batches_by_clip(SamplerConfig(balance_lengths=False))
    assert all(names == {"long"} and 60 <= frames <= 200 for frames, names in old)
    # With it, a batch is cut to a short clip's length as often as a frame drawn at random
    # falls in a short clip (120 / 420 = 0.29), and then draws only from clips that short.
    new = _batches_by_clip(SamplerConfig())
    short = [(frames, names) for frames, names in new if names != {"long"}]
    assert 0.2 < len(short) / len(new) < 0.37
    assert all(frames == 40 and all(n.startswith("short") for n in names) for frames, names in short)
    assert len(set().union(*(names for _, names in short))) == 3
    assert all(60 <= frames <= 200 for frames, names in new if names == {"long"})


def test_upper_body_swap_takes_torso_and_arms_from_a_second_window():
    """With the swap on, each sample draws a second window (the donor) and takes the spine, head
    and arms from it; legs, root and contacts stay the first window's. One walking clip and one
    standing still in the identity pose (both feet down) make every part's source readable."""
    import dataclasses

    from model.library import MotionLibrary
    from model.synthetic import walking_clip

    walk = walking_clip(100, name="walk")
    still = dataclasses.replace(walk, name="still", rotations=Q.np_qidentity((100, S.NUM_JOINTS)).astype(np.float32),
                                contacts=np.ones((100, 2), dtype=bool))
    assert S.UPPER_BODY == (7, 8, 9, 10, 11, 12, 13, 14, 15, 16)
    rotated = list(S.ROTATED_JOINTS)
    legs = [rotated.index(j) for j in (1, 2, 4, 5)]
    upper = [rotated.index(j) for j in S.UPPER_BODY if j in rotated]
    identity = torch.tensor([1.0, 0.0, 0.0, 0.0])

    def is_identity(q: torch.Tensor) -> bool:
        return bool(torch.allclose(q.abs(), identity.expand_as(q), atol=1e-6))

    config = SamplerConfig(upper_body_swap_probability=1.0, mirror_probability=0.0)
    sampler = _RecordingSampler(MotionLibrary((walk, still)), config, seed=11)
    combinations = set()
    for _ in range(40):
        sampler.picked.clear()
        batch = sampler.sample(1, frames=40, clean=True)
        base, donor = sampler.picked  # one window for the sample, one for its upper body
        q = batch.quats[0]
        assert is_identity(q[:, legs]) == (base == "still")
        assert is_identity(q[:, upper]) == (donor == "still")
        assert bool(batch.contacts.all()) == (base == "still")
        combinations.add((base, donor))
    assert {("walk", "still"), ("still", "walk")} <= combinations
    # Off (the default): one window per sample, nothing swapped.
    sampler = _RecordingSampler(MotionLibrary((walk, still)), SamplerConfig(mirror_probability=0.0), seed=11)
    for _ in range(10):
        sampler.picked.clear()
        batch = sampler.sample(1, frames=40, clean=True)
        assert len(sampler.picked) == 1
        q = batch.quats[0]
        assert is_identity(q[:, legs]) == is_identity(q[:, upper]) == (sampler.picked[0] == "still")


def test_tpose_samples_have_identity_local_rotations(library):
    b = Sampler(library, seed=0).sample_tpose(3, frames=8)
    assert torch.allclose(b.quats[:, :, 1:], Q.qidentity((3, 8, 11)))


def test_validation_scores_every_clip_whole_weighted_by_its_frames(tmp_path, library):
    from model.library import MotionLibrary
    from model.synthetic import walking_clip
    from model.train import val_mpjpe_mm

    # 40- and 90-frame clips could never fill the old 120-frame validation window.
    val = MotionLibrary(tuple(walking_clip(n, name=f"v{n}") for n in (40, 90, 300)))
    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), epochs=1, **SMALL), library=library, val_library=val)
    batches = trainer.val_batches
    assert [b.positions.shape[:2] for b in batches] == [(1, 40), (1, 90), (1, 300)]
    # Pooled over frames: the 300-frame clip weighs 300 / 430, by hand from each clip's score.
    each = [val_mpjpe_mm(trainer.net, [b]) for b in batches]
    assert len(set(each)) == 3
    assert val_mpjpe_mm(trainer.net, batches) == pytest.approx(np.dot(each, [40, 90, 300]) / 430, rel=1e-6)
    assert val_mpjpe_mm(trainer.net, batches[1]) == pytest.approx(each[1])


def test_a_best_score_of_another_validation_measure_is_not_carried_into_a_resume(tmp_path, library):
    cfg = TrainConfig(data=(), out=str(tmp_path), epochs=1, **SMALL)
    trainer = Trainer(cfg, library=library, val_library=library)
    trainer.fit()
    obj = CK.load_dict(tmp_path / "last.pt")
    assert obj["val_metric"] == "whole clips" and obj["best_val_mpjpe_mm"] is not None
    fresh = Trainer(cfg, library=library, val_library=library)
    fresh.load(obj)
    assert fresh.best_val == obj["best_val_mpjpe_mm"]
    del obj["val_metric"]  # a checkpoint from before: its best came from 120-frame windows
    older = Trainer(cfg, library=library, val_library=library)
    older.load(obj)
    assert older.best_val is None


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_training_reduces_loss_on_a_tiny_library(tmp_path, library, precision):
    torch.manual_seed(0)
    cfg = TrainConfig(data=(), out=str(tmp_path), epochs=30, lr=3e-3, precision=precision, **{**SMALL, "channels": 64})
    trainer = Trainer(cfg, library=library)
    from model.train import compute_feature_stats, val_mpjpe_mm
    compute_feature_stats(trainer.net, trainer.sampler, batches=2, batch_size=4)
    fixed = Sampler(library, seed=99).sample(8, frames=60, clean=True)
    before = val_mpjpe_mm(trainer.net, fixed)
    losses = [trainer.train_step() for _ in range(80)]
    after = val_mpjpe_mm(trainer.net, fixed)
    assert after < 0.75 * before, (before, after)
    assert np.mean([l.position for l in losses[-10:]]) < np.mean([l.position for l in losses[:10]])
    assert np.mean([l.contact for l in losses[-10:]]) < np.mean([l.contact for l in losses[:10]])


def test_bf16_autocast_reaches_the_body_but_not_the_heads(library):
    net = MotioNet(NetworkConfig(channels=32, stages=1, dropout=0.0)).eval()
    seen = {}
    layers = {"E_Q stage": net.rotation.stages[0][0][0], "E_Q head": net.rotation.head, "E_S head": net.skeleton.head}
    for name, layer in layers.items():
        layer.register_forward_hook(lambda mod, inp, out, name=name: seen.__setitem__(name, out.dtype))
    b = Sampler(library, seed=3).sample(2, frames=40)
    with torch.no_grad():
        reference = net(b.uv, b.confidence)
        assert set(seen.values()) == {torch.float32}
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mixed = net(b.uv, b.confidence)
    assert seen == {"E_Q stage": torch.bfloat16, "E_Q head": torch.float32, "E_S head": torch.float32}
    for name, a, m in zip(("bones", "quats", "depth", "logits"), reference, mixed):
        assert m.dtype == torch.float32, name
        # bf16 keeps 8 bits of mantissa: agreement to about 1 %, not bit for bit
        torch.testing.assert_close(m, a, rtol=0.03, atol=0.03, msg=name)
        assert not torch.equal(m, a), name


def test_bf16_training_keeps_fp32_weights_in_its_checkpoints(tmp_path, library):
    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), epochs=1, precision="bf16", **SMALL), library=library)
    trainer.fit()
    obj = CK.load_dict(tmp_path / "last.pt")
    assert obj["train_config"]["precision"] == "bf16"
    floats = [v for part in ("model", "disc") for v in obj[part].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float32 for v in floats)
    with pytest.raises(ValueError, match="precision"):
        Trainer(TrainConfig(data=(), out=str(tmp_path), precision="fp16", **SMALL), library=library)


def test_wide_cameras_reach_the_training_samples(tmp_path, library):
    """--cameras wide: the training sampler draws pitches up to 60 degrees and off-centre views;
    the default keeps the old ranges; an unknown name is refused."""
    from model import camera as C

    for name, top in (("wide", 50.0), ("default", 31.0)):
        trainer = Trainer(TrainConfig(data=(), out=str(tmp_path / name), cameras=name, **SMALL), library=library)
        batch = trainer.sampler.sample(64)
        pitch, _ = C.pitch_roll_deg(batch.up.numpy())
        assert (pitch.max() > top) == (name == "wide")
    with pytest.raises(InputError, match="training cameras"):
        Trainer(TrainConfig(data=(), out=str(tmp_path / "x"), cameras="fisheye", **SMALL), library=library)


def test_mixed_cameras_split_the_samples_between_the_two_ranges(tmp_path, library):
    """--cameras mixed: each window is seen by the default or the widened cameras, about half
    and half. Pitches above the default's 30 degrees come only from the wide half, whose share
    over 256 windows must be near 0.5 of the wide range's share above 30 (5/8 of -20..60)."""
    from model import camera as C

    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), cameras="mixed", **SMALL), library=library)
    assert trainer.sampler.config.camera == C.CameraRanges()
    assert trainer.sampler.config.second_camera == C.WIDE_CAMERAS
    pitch, roll = C.pitch_roll_deg(trainer.sampler.sample(256).up.numpy())
    high = float(np.mean(pitch > 31.0))  # expected 0.5 * (60 - 31) / 80 = 0.18
    assert 0.09 < high < 0.28, high
    # the off-centre turn adds up to atan(0.18) = 10.2 degrees of pitch to the wide half
    assert pitch.max() < 71.0 and pitch.min() > -31.0


def test_high_cameras_only_look_down(tmp_path, library):
    """--cameras high: the high-view network's samples are seen from 20-60 degrees above (plus
    up to atan(0.18) = 10.2 degrees from the off-centre turn), never from the default cameras'
    low range, and about uniformly over it."""
    from model import camera as C

    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), cameras="high", **SMALL), library=library)
    assert trainer.sampler.config.camera == C.HIGH_CAMERAS and trainer.sampler.config.second_camera is None
    pitch, roll = C.pitch_roll_deg(trainer.sampler.sample(256).up.numpy())
    assert pitch.min() > 20.0 - 10.3 and pitch.max() < 60.0 + 10.3
    assert 0.35 < float(np.mean(pitch > 40.0)) < 0.65, pitch  # half of 20..60 lies above 40
    assert np.abs(roll).max() > 8.0  # the widened roll, not the default's ~4 degrees


def test_generator_scores_pass_the_same_gradient_to_rotations_and_none_to_d(tmp_path, library):
    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), **SMALL), library=library)
    quats = Q.qnormalize(torch.randn(3, 20, 12, 4)).requires_grad_()
    (expected,) = torch.autograd.grad(trainer.disc(quats).square().sum(), quats)
    trainer._scores_for_generator(quats).square().sum().backward()
    torch.testing.assert_close(quats.grad, expected)
    assert all(p.grad is None for p in trainer.disc.parameters())


def test_foot_velocity_loss_by_hand():
    from model import losses as L
    from model.sampler import Batch

    T = 4
    positions = torch.zeros(1, T, S.NUM_JOINTS, 3)
    right, left = S.FEET
    positions[0, :, right, 0] = 0.1 * torch.arange(T)  # slides 0.1 per frame while in contact
    positions[0, :, left, 1] = 1.0 * torch.arange(T)  # swings 1.0 per frame in the air
    contacts = torch.zeros(1, T, 2)
    contacts[0, :, 0] = 1.0
    contacts[0, 3, 0] = 0.0  # lifts off for the last frame: pairs (0,1) and (1,2) count
    root = torch.tensor([0.5, 0.2, -10.0]).expand(1, T, 3)
    batch = Batch(uv=torch.zeros(1, T, 17, 2), confidence=torch.ones(1, T, 17), bones=torch.ones(1, 10),
                  quats=torch.zeros(1, T, 12, 4), positions=positions, root=root, depth=torch.full((1, T), 10.0),
                  contacts=contacts, metres_per_unit=torch.ones(1))
    # the true depth: the predicted root is still, so the ankle's speed is its own
    assert float(L.foot_velocity_loss(batch, positions, batch.depth)) == pytest.approx(0.1, rel=1e-6)
    # a root depth growing 1.0 per frame moves the planted foot by the root's motion too:
    # root(d) = (u*d, v*d, -d) with (u, v) = (0.05, 0.02), so each frame adds (0.05, 0.02, -1)
    depth = 10.0 + torch.arange(T, dtype=torch.float32)[None]
    step = float(np.linalg.norm([0.1 + 0.05, 0.02, -1.0]))
    assert float(L.foot_velocity_loss(batch, positions, depth)) == pytest.approx(step, rel=1e-5)


def test_checkpoint_reload_predicts_identically(tmp_path, library):
    cfg = TrainConfig(data=(), out=str(tmp_path), epochs=1, **SMALL)
    trainer = Trainer(cfg, library=library)
    trainer.fit()
    obj = CK.load_dict(tmp_path / "last.pt")
    net = CK.network_from_dict(obj)
    trainer.net.eval()
    b = trainer.sampler.sample(2, frames=30)
    with torch.no_grad():
        for a, c in zip(trainer.net(b.uv, b.confidence), net(b.uv, b.confidence)):
            assert torch.equal(a, c)
    # fp16 shipped weights stay close
    CK.export_weights(obj, tmp_path / "w.pt")
    small = CK.network_from_dict(CK.load_dict(tmp_path / "w.pt"))
    with torch.no_grad():
        assert torch.allclose(small(b.uv, b.confidence)[1], net(b.uv, b.confidence)[1], atol=2e-2)


def test_resume_continues_exactly(tmp_path, library):
    straight = Trainer(TrainConfig(data=(), out=str(tmp_path / "a"), epochs=2, **SMALL), library=library)
    straight.fit()
    first = Trainer(TrainConfig(data=(), out=str(tmp_path / "b"), epochs=2, **SMALL), CtrlCAtStep3(), library=library)
    with pytest.raises(KeyboardInterrupt):
        first.fit()
    assert CK.load_dict(tmp_path / "b" / "last.pt")["step"] == 3
    resumed = Trainer(TrainConfig(data=(), out=str(tmp_path / "b"), epochs=2, **SMALL), library=library)
    resumed.fit(resume=True)
    assert resumed.step == straight.step == 6
    for (k, a), (_, b) in zip(straight.net.state_dict().items(), resumed.net.state_dict().items()):
        assert torch.equal(a, b), k


def test_weight_average_follows_the_ema_recurrence_and_is_what_checkpoints_ship(tmp_path, library):
    # Decay 0.75 by hand: the average starts as the first step's weights, then
    # avg <- 0.75 avg + 0.25 w after every later step.
    trainer = Trainer(TrainConfig(data=(), out=str(tmp_path), epochs=1, ema=0.75, **SMALL), library=library)
    by_hand = None
    for _ in range(3):
        trainer.train_step()
        w = {k: v.detach().clone() for k, v in trainer.net.state_dict().items() if v.is_floating_point()}
        by_hand = w if by_hand is None else {k: 0.75 * by_hand[k] + 0.25 * w[k] for k in w}
    path = trainer.save()
    obj = CK.load_dict(path)
    assert obj["ema_updates"] == 3
    moved = 0
    for k, expected in by_hand.items():
        torch.testing.assert_close(obj["model"][k], expected, rtol=1e-5, atol=1e-6, msg=k)
        assert torch.equal(obj["model_train"][k], trainer.net.state_dict()[k]), k
        moved += not torch.allclose(obj["model"][k], obj["model_train"][k])
    assert moved > 10  # the average really differs from the raw weights
    # Inference (and --export) loads the average.
    loaded = CK.network_from_dict(obj).state_dict()
    for k, expected in by_hand.items():
        torch.testing.assert_close(loaded[k], expected, rtol=1e-5, atol=1e-6, msg=k)


def test_resume_with_a_weight_average_continues_exactly(tmp_path, library):
    cfg = dict(data=(), epochs=2, ema=0.9, **SMALL)
    straight = Trainer(TrainConfig(out=str(tmp_path / "a"), **cfg), library=library)
    straight.fit()
    first = Trainer(TrainConfig(out=str(tmp_path / "b"), **cfg), CtrlCAtStep3(), library=library)
    with pytest.raises(KeyboardInterrupt):
        first.fit()
    assert CK.load_dict(tmp_path / "b" / "last.pt")["ema_updates"] == 3
    resumed = Trainer(TrainConfig(out=str(tmp_path / "b"), **cfg), library=library)
    resumed.fit(resume=True)
    a, b = (CK.load_dict(tmp_path / d / "last.pt") for d in ("a", "b"))
    assert a["ema_updates"] == b["ema_updates"] == 6
    for key in ("model", "model_train"):
        for k in a[key]:
            assert torch.equal(a[key][k], b[key][k]), (key, k)


def test_corrupt_and_foreign_checkpoints_are_clear_errors(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="bad.pt"):
        CK.load_dict(bad)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(InputError, match="not a motionet checkpoint"):
        CK.load_dict(foreign)

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    evil = tmp_path / "evil.pt"
    torch.save({"format": CK.FORMAT, "x": Evil()}, evil)
    with pytest.raises(InputError):
        CK.load_dict(evil)  # weights_only refuses to run pickled code


def test_checkpoint_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "c.pt"
    CK.save_atomic({"format": CK.FORMAT, "version": 1, "a": torch.ones(3)}, path)

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(RuntimeError):
        CK.save_atomic({"format": CK.FORMAT, "a": torch.zeros(3)}, path)
    assert torch.equal(CK.load_dict(path)["a"], torch.ones(3))  # old file intact
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]  # no temp files left


def test_ctrl_c_during_a_checkpoint_save_is_raised_after_the_file_is_whole(tmp_path, monkeypatch):
    """Ctrl-C while torch.save writes (sent from inside the write, so it lands mid-file): the
    KeyboardInterrupt comes after the file is in place, and the file loads. Before, the
    interrupted zip writer raised its own RuntimeError ("unexpected pos ...") instead, and an
    interrupted training reported an error, not a saved checkpoint (seen once in CI under
    `motionet train --processes 2`)."""
    import os
    import signal

    real_save = torch.save

    def save_with_ctrl_c(obj, f, *a, **k):
        os.kill(os.getpid(), signal.SIGINT)  # the handler runs between bytecodes: mid-save
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save_with_ctrl_c)
    path = tmp_path / "last.pt"
    with pytest.raises(KeyboardInterrupt):
        CK.save_atomic({"format": CK.FORMAT, "version": 1, "a": torch.arange(100000.0)}, path)
    assert torch.equal(CK.load_dict(path)["a"], torch.arange(100000.0))
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is back


def test_ctrl_c_deferred_outside_the_main_thread_does_nothing():
    import threading

    from model.atomic import ctrl_c_deferred

    ran = []

    def work():
        with ctrl_c_deferred():
            ran.append(True)

    worker = threading.Thread(target=work)
    worker.start()
    worker.join()
    assert ran == [True]


def test_resume_accepts_older_configs_and_refuses_unknown_ones(tmp_path, library):
    out = tmp_path / "run"
    Trainer(TrainConfig(data=(), out=str(out), epochs=1, **SMALL), library=library).fit()
    obj = torch.load(out / "last.pt", weights_only=True)
    # a checkpoint from before NetworkConfig had dilation_growth resumes (the default is 1)
    older = {**obj, "network_config": {k: v for k, v in obj["network_config"].items() if k != "dilation_growth"}}
    CK.save_atomic(older, out / "last.pt")
    again = Trainer(TrainConfig(data=(), out=str(out), epochs=2, **SMALL), library=library)
    again.fit(resume=True)
    assert again.step == 2 * again.steps_per_epoch
    # one with a field this version does not know is a clear error naming the file
    obj = torch.load(out / "last.pt", weights_only=True)
    CK.save_atomic({**obj, "network_config": {**obj["network_config"], "experts": 4}}, out / "last.pt")
    with pytest.raises(InputError, match="unknown network configuration"):
        Trainer(TrainConfig(data=(), out=str(out), epochs=3, **SMALL), library=library).fit(resume=True)


def test_explicit_stage_dilations_set_the_receptive_field():
    from model.network import receptive_field

    cfg = NetworkConfig(channels=16, stages=3, dilations=[1, 1, 3])  # a list, as a checkpoint stores it
    assert cfg.dilations == (1, 1, 3) and cfg.stage_dilations() == (1, 1, 3)
    assert receptive_field(cfg) == 1 + 4 * (1 + 1 + 3)  # k=5 reaches 2 * dilation frames either side
    net = MotioNet(cfg)
    assert [branches[0][0].dilation for branches in net.rotation.stages] == [(1,), (1,), (3,)]
    assert NetworkConfig(**cfg.to_dict()) == cfg
    # without explicit dilations the stored config is what older files hold (they compare equal)
    assert "dilations" not in NetworkConfig().to_dict()
    with pytest.raises(ValueError, match="one dilation"):
        NetworkConfig(stages=2, dilations=(1, 1, 3))
    with pytest.raises(ValueError):
        NetworkConfig(stages=1, dilations=(0,))


def test_init_from_grows_a_trained_network_without_changing_its_output(tmp_path, library):
    small = dict(SMALL, stages=2)
    Trainer(TrainConfig(data=(), out=str(tmp_path / "base"), epochs=1, **small), library=library).fit()
    base = CK.network_from_dict(CK.load_dict(tmp_path / "base" / "last.pt"))
    grown_cfg = TrainConfig(data=(), out=str(tmp_path / "grown"), epochs=1, init_from=str(tmp_path / "base" / "last.pt"),
                            dilations=(1, 1, 3), dropout=0.0, **{**small, "stages": 3})
    grown = Trainer(grown_cfg, library=library)
    grown.initialise_from(tmp_path / "base" / "last.pt")
    grown.net.eval()
    b = grown.sampler.sample(2, frames=40)
    with torch.no_grad():
        for a, c in zip(base(b.uv, b.confidence), grown.net(b.uv, b.confidence)):
            assert torch.equal(a, c)  # the new stage adds exactly zero at first
        # feature statistics come from the file, not from a fresh estimate
        assert torch.equal(grown.net.norm.mean, base.norm.mean)
    # ... and it trains: the new stage's BatchNorm scales move away from zero
    grown.net.train()
    for _ in range(3):
        grown.train_step()
    assert float(grown.net.rotation.stages[2][0][1].weight.detach().abs().sum()) > 0
    # fit() with init_from starts from the file (no feature statistics recomputed) and saves the grown config
    fitted = Trainer(grown_cfg, library=library)
    fitted.fit()
    saved = CK.load_dict(tmp_path / "grown" / "last.pt")
    assert saved["network_config"]["dilations"] == [1, 1, 3] and saved["network_config"]["dropout"] == 0.0
    assert torch.equal(CK.network_from_dict(saved).norm.std, base.norm.std)
    # an fp16 inference weights file (no discriminator) works as a starting point too
    CK.export_weights(CK.load_dict(tmp_path / "base" / "last.pt"), tmp_path / "w.pt")
    from_weights = Trainer(TrainConfig(data=(), out=str(tmp_path / "fw"), epochs=1, init_from=str(tmp_path / "w.pt"), **small),
                           library=library)
    from_weights.initialise_from(tmp_path / "w.pt")
    from_weights.net.eval()
    shipped_like = CK.network_from_dict(CK.load_dict(tmp_path / "w.pt"))
    with torch.no_grad():
        for a, c in zip(shipped_like(b.uv, b.confidence), from_weights.net(b.uv, b.confidence)):
            assert torch.equal(a, c)


def test_init_from_refuses_a_network_that_does_not_fit(tmp_path, library):
    Trainer(TrainConfig(data=(), out=str(tmp_path / "base"), epochs=1, **SMALL), library=library).fit()
    source = tmp_path / "base" / "last.pt"
    wider = Trainer(TrainConfig(data=(), out=str(tmp_path / "w"), epochs=1, init_from=str(source), **{**SMALL, "channels": 48}),
                    library=library)
    with pytest.raises(InputError, match="do not fit") as info:
        wider.fit()
    assert "last.pt" in str(info.value)
    # fewer stages than the file: the file's extra stage has nowhere to go
    two = tmp_path / "two"
    Trainer(TrainConfig(data=(), out=str(two), epochs=1, **{**SMALL, "stages": 2}), library=library).fit()
    one = Trainer(TrainConfig(data=(), out=str(tmp_path / "o"), epochs=1, init_from=str(two / "last.pt"), **SMALL), library=library)
    with pytest.raises(InputError, match="do not fit"):
        one.fit()


def test_learning_rate_follows_a_cosine_and_never_rises_above_the_start(library):
    trainer = Trainer(TrainConfig(data=(), out="unused", epochs=2, lr=1e-3, lr_final=5e-5, **SMALL), library=library)
    total = trainer.total_steps
    for step, expected in ((0, 1e-3), (total // 2, 5e-5 + 0.5 * (1e-3 - 5e-5)), (total, 5e-5)):
        trainer.step = step
        assert trainer._lr() == pytest.approx(expected, rel=1e-6)
    # a fine-tune asked for a rate below lr_final stays at it instead of climbing to lr_final
    low = Trainer(TrainConfig(data=(), out="unused", epochs=2, lr=1e-6, lr_final=5e-5, **SMALL), library=library)
    rates = []
    for step in range(low.total_steps + 1):
        low.step = step
        rates.append(low._lr())
    assert max(rates) == pytest.approx(1e-6)


class OneSecondPerStep(SilentReporter):
    """A fake training clock that advances one second per step, read by the trainer; it records
    the learning rate each step used and can stand in for Ctrl-C at a given step."""

    def __init__(self, trainer: Trainer, interrupt_at: int | None = None, start: float = 1000.0):
        self.now, self.trainer, self.interrupt_at, self.rates = start, trainer, interrupt_at, []
        trainer.clock = lambda: self.now
        trainer.reporter = self

    def step(self, step, losses, fps):
        self.now += 1.0
        self.rates.append(self.trainer.opt_g.param_groups[0]["lr"])
        if step == self.interrupt_at:
            raise KeyboardInterrupt


def _cosine(progress, lr=1e-3, lr_final=5e-5):
    return lr_final + 0.5 * (lr - lr_final) * (1 + np.cos(np.pi * progress))


def test_minutes_anneal_the_learning_rate_over_time_and_stop_at_an_epoch_end(tmp_path, library):
    # 0.1 min = 6 s at one second per step: step s (1-based) runs at progress (s - 1) / 6, the
    # budget is spent after step 6, which ends an epoch of 3 steps, long before 100 epochs.
    cfg = TrainConfig(data=(), out=str(tmp_path), epochs=100, minutes=0.1, **SMALL)
    trainer = Trainer(cfg, library=library, val_library=library)
    clock = OneSecondPerStep(trainer)
    result = trainer.fit()
    assert result.steps == 6 and trainer.total_steps == 300
    np.testing.assert_allclose(clock.rates, [_cosine(s / 6) for s in range(6)], rtol=1e-9)
    obj = CK.load_dict(tmp_path / "last.pt")
    assert obj["elapsed_seconds"] == pytest.approx(6.0)
    # the last epoch is validated although it is not the 100th
    assert obj["history"][-1]["epoch"] == 2 and obj["history"][-1]["val_mpjpe_mm"] is not None


def test_minutes_survive_a_resume_with_the_same_schedule(tmp_path, library):
    # 0.15 min = 9 s: nine steps straight, or three, Ctrl-C, and six more after --resume.
    cfg = dict(data=(), epochs=100, minutes=0.15, **SMALL)
    straight = Trainer(TrainConfig(out=str(tmp_path / "a"), **cfg), library=library)
    straight_clock = OneSecondPerStep(straight)
    straight.fit()
    first = Trainer(TrainConfig(out=str(tmp_path / "b"), **cfg), library=library)
    OneSecondPerStep(first, interrupt_at=3)
    with pytest.raises(KeyboardInterrupt):
        first.fit()
    assert CK.load_dict(tmp_path / "b" / "last.pt")["elapsed_seconds"] == pytest.approx(3.0)
    resumed = Trainer(TrainConfig(out=str(tmp_path / "b"), **cfg), library=library)
    resumed_clock = OneSecondPerStep(resumed, start=50.0)  # a new process's clock reads anything
    resumed.fit(resume=True)
    assert straight.step == resumed.step == 9
    assert resumed_clock.rates == straight_clock.rates[3:]
    for (k, a), (_, b) in zip(straight.net.state_dict().items(), resumed.net.state_dict().items()):
        assert torch.equal(a, b), k


def test_bf16_on_a_cpu_without_native_bf16_warns_and_still_trains(tmp_path, library, monkeypatch):
    import model.train as T

    class Messages(SilentReporter):
        def __init__(self):
            self.lines = []

        def message(self, text):
            self.lines.append(text)

    monkeypatch.setattr(T, "_native_bf16", lambda: False)
    messages = Messages()
    Trainer(TrainConfig(data=(), out=str(tmp_path), epochs=1, precision="bf16", **SMALL), messages, library=library).fit()
    assert any("no native bf16" in line for line in messages.lines), messages.lines
    assert CK.load_dict(tmp_path / "last.pt")["step"] == SMALL["steps_per_epoch"]
