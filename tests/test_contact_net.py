"""The contact network (`model.contact_net`) and the view networks' training loop
(`model.view_train`): its receptive field, exact mirror symmetry, weights files, its place in
the predictor, and a short training on synthetic walks that must beat always saying "contact"."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model import skeleton as S
from model import view_train as VT
from model.contact_net import ContactNet, estimate_contacts, load_contacts, save_contacts
from model.errors import InputError
from model.gravity import GravityNet, save_gravity
from model.synthetic import walking_library
from model.view_net import ViewNetConfig, receptive_field

SMALL = ViewNetConfig(channels=16, dilations=(1, 2, 4))


def _keypoints(frames: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    uv = S.tpose_positions(np.full(10, 0.2))[:, :2][None] * np.array([0.5, 0.5]) + 0.05
    uv = uv + 0.01 * rng.standard_normal((frames, 17, 2))
    return uv, np.ones((frames, 17))


def test_one_frame_reaches_only_the_receptive_field():
    """A change of one frame's features moves the outputs of the frames within the receptive
    field (15 frames for dilations 1, 2, 4) and no others. (Features, not keypoints: the shared
    preprocessing scales each clip by a statistic of the whole clip.)"""
    torch.manual_seed(0)
    net = ContactNet(SMALL).eval()
    assert receptive_field(SMALL) == 15
    x = torch.randn(1, net.norm.mean.shape[0], 80)
    base = net.head(net.body(x))
    x[0, :, 40] += 1.0
    changed = torch.nonzero((net.head(net.body(x)) - base).abs().amax(dim=1)[0] > 1e-6).flatten().numpy()
    assert base.shape == (1, 2, 80)
    assert changed.min() == 40 - 7 and changed.max() == 40 + 7


def test_mirrored_clip_gives_the_feet_swapped():
    """estimate_contacts averages the clip with its mirror image, so a mirrored clip's answer is
    exactly the original's with right and left swapped."""
    torch.manual_seed(1)
    net = ContactNet(SMALL).eval()
    uv, conf = _keypoints(50, seed=3)
    conf[10:14, 3] = 0.0
    uv[10:14, 3] = 0.0
    direct = estimate_contacts(net, uv, conf)
    mirror = list(S.MIRROR)
    mirrored = estimate_contacts(net, uv[:, mirror] * np.array([-1.0, 1.0]), conf[:, mirror])
    assert direct.shape == (50, 2) and np.all((direct > 0) & (direct < 1))
    np.testing.assert_allclose(mirrored, direct[:, ::-1], atol=1e-6)


def test_weights_round_trip_and_bad_files_are_one_line_errors(tmp_path):
    torch.manual_seed(2)
    net = ContactNet(SMALL).eval()
    uv, conf = _keypoints(30)
    save_contacts(net, tmp_path / "c.pt", {"note": "test"})
    np.testing.assert_allclose(estimate_contacts(load_contacts(tmp_path / "c.pt"), uv, conf),
                               estimate_contacts(net, uv, conf), atol=1e-7)
    with pytest.raises(InputError, match="no such contact weights file"):
        load_contacts(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a motionet contact weights file"):
        load_contacts(tmp_path / "junk.pt")
    save_gravity(GravityNet(SMALL), tmp_path / "g.pt")
    with pytest.raises(InputError, match="not a motionet contact weights file"):
        load_contacts(tmp_path / "g.pt")


def test_the_predictor_takes_its_contacts_from_the_contact_network():
    from model.inference import Predictor
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    net = ContactNet(SMALL).eval()
    predictor = Predictor(MotioNet(NetworkConfig(channels=16, stages=2)).eval(), source="random-init", refine=None)
    pts = np.zeros((30, 17, 3))
    pts[..., :2] = S.tpose_positions(np.full(10, 0.2))[:, :2] * np.array([300, -300]) + [320, 240]
    pts[..., 1] += np.linspace(0, 20, 30)[:, None]
    pts[..., 2] = 0.9
    kp = Keypoints2D(pts, 30.0, (640, 480), "test")
    head = predictor.predict(kp).contacts
    predictor.contact_net = net
    motion = predictor.predict(kp)
    from model import camera as C

    uv = C.pixels_to_normalised(pts[..., :2], kp.image_size, C.default_focal_px(kp.image_size))
    np.testing.assert_allclose(motion.contacts, estimate_contacts(net, uv, pts[..., 2]), atol=1e-6)
    assert not np.allclose(motion.contacts, head)


def test_a_short_training_learns_walking_contacts_and_resumes(tmp_path):
    """A few hundred steps on synthetic walks (feet planted in turn) beat the constant answer
    "always in contact" on a walk it did not train on; the checkpoint resumes and refuses to
    resume as the other task."""
    torch.manual_seed(0)
    lib = walking_library(clips=3, frames=200, seed=0)
    held_out = walking_library(clips=1, frames=200, seed=7)
    cfg = VT.ViewTrainConfig(steps=300, batch_size=8, lr=3e-3, checkpoint_every=100, seed=0)
    net = VT.train(lib, tmp_path / "run", cfg, SMALL, val_library=held_out, log=lambda s: None,
                   task=VT.TASKS["contacts"])
    assert (tmp_path / "run" / "contacts.pt").exists()
    score = VT.score_contacts(net, held_out, clean=True)
    share = score["contact_share_true"]
    assert 0.2 < share < 0.9  # both classes are there
    always = 2 * share / (1 + share)  # F1 of "always in contact"
    assert min(score["f1_right"], score["f1_left"]) > always + 0.05
    more = VT.ViewTrainConfig(steps=320, batch_size=8, lr=3e-3, checkpoint_every=100, seed=0)
    VT.train(lib, tmp_path / "run", more, SMALL, resume=True, log=lambda s: None, task=VT.TASKS["contacts"])
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=False)["step"] == 320
    with pytest.raises(ValueError, match="contacts network, not gravity"):
        VT.train(lib, tmp_path / "run", more, SMALL, resume=True, log=lambda s: None, task=VT.TASKS["gravity"])


def test_the_contact_threshold_shift_puts_the_threshold_at_one_half():
    from model.inference import shift_contact_threshold

    p = np.array([[0.05, 0.2], [0.3, 0.5], [0.7, 0.95]])
    np.testing.assert_array_equal(shift_contact_threshold(p, 0.5), p)
    shifted = shift_contact_threshold(p, 0.3)
    assert shifted[1, 0] == pytest.approx(0.5)
    assert np.all(np.diff(shifted.ravel()[np.argsort(p.ravel())]) > 0)  # order kept
    assert np.array_equal(shifted > 0.5, p > 0.3 + 1e-12)
    # by hand: logit(0.7) - logit(0.3) = 2 ln(7/3)
    assert shifted[2, 0] == pytest.approx(1 / (1 + np.exp(-2 * np.log(7 / 3))))
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        shift_contact_threshold(p, 1.0)


def test_view_training_passes_the_upper_body_swap_to_its_sampler():
    """`--upper-body-swap P` reaches the training sampler (and only it: the evaluation sampler
    scores clips as recorded); a share outside [0, 1] is refused with one line."""
    lib = walking_library(clips=2, frames=60, seed=1)
    train_sampler = VT._sampler(lib, VT.ViewTrainConfig().cameras, seed=0, upper_body_swap=0.4)
    assert train_sampler.config.upper_body_swap_probability == 0.4
    plain = VT._sampler(lib, VT.ViewTrainConfig().cameras, seed=0)
    assert plain.config.upper_body_swap_probability == 0.0
    scoring = VT._sampler(lib, VT.ViewTrainConfig().cameras, seed=0, evaluation=True, upper_body_swap=0.4)
    assert scoring.config.upper_body_swap_probability == 0.0
    with pytest.raises(SystemExit):
        VT.main(["--data", "nowhere", "--out", "nowhere", "--upper-body-swap", "1.5"])
