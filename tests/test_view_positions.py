"""Input features version 4 for the view networks: version 2 with the root's place in the image
and each frame's body size against the clip's appended, checked by hand; a version-2 gravity
network grown to version 4 that computes exactly what it did; and a short fine-tune from it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model import view_train as VT
from model.gravity import GravityNet, estimate_gravity, load_gravity, save_gravity
from model.preprocess import NUM_FEATURES, POSITION_SCALE, make_features, reads_gravity
from model.synthetic import walking_library
from model.view_net import ViewNetConfig, with_appended_inputs

SMALL = ViewNetConfig(channels=16, dilations=(1, 2))


def test_version_4_is_version_2_with_the_root_place_and_the_size_per_frame_by_hand():
    """One body shape at root r_t, scaled by s_t: the root feature is 10 r_t and the size
    feature 10 log(s_t / median s), whatever the shape."""
    rng = np.random.default_rng(0)
    shape = rng.normal(0.0, 0.1, (17, 2))
    shape[0] = 0.0
    T = 9
    sizes = np.array([1.0, 1.1, 0.9, 1.2, 1.0, 0.8, 1.05, 1.3, 1.0])
    roots = np.stack([np.linspace(-0.2, 0.3, T), np.linspace(0.1, -0.1, T)], axis=1)
    uv = roots[:, None, :] + sizes[:, None, None] * shape[None]
    conf = np.ones((T, 17))
    u, c = torch.tensor(uv[None]), torch.tensor(conf[None])
    v2, v4 = make_features(u, c, 2), make_features(u, c, 4)
    assert v4.shape == (1, NUM_FEATURES[4], T) and NUM_FEATURES[4] == NUM_FEATURES[2] + 3
    assert torch.equal(v4[:, : NUM_FEATURES[2]], v2)
    extra = v4[0, NUM_FEATURES[2]:].numpy()
    np.testing.assert_allclose(extra[:2].T, POSITION_SCALE * roots, atol=1e-9)
    np.testing.assert_allclose(extra[2], POSITION_SCALE * np.log(sizes / np.median(sizes)), atol=1e-9)
    # a frame with too few joints has no size of its own: the clip's (0 in the log)
    few = conf.copy()
    few[4, 4:] = 0.0
    v4_few = make_features(u, torch.tensor(few[None]), 4)[0, NUM_FEATURES[2] + 2].numpy()
    assert v4_few[4] == 0.0
    assert not reads_gravity(4) and reads_gravity(3) and not reads_gravity(2)


def test_a_version_2_gravity_network_grown_to_version_4_computes_exactly_the_same():
    torch.manual_seed(0)
    old = GravityNet(SMALL).eval()
    with torch.no_grad():  # non-trivial standardisation, so the copy is checked too
        old.norm.mean.normal_(0.0, 0.1)
        old.norm.std.uniform_(0.5, 2.0)
    grown = GravityNet(ViewNetConfig(channels=16, dilations=(1, 2), features=4))
    grown.load_state_dict(with_appended_inputs(old.state_dict(), 2, 4))
    grown.eval()
    rng = np.random.default_rng(1)
    uv = rng.normal(0.0, 0.1, (40, 17, 2)) + np.linspace(0.0, 0.2, 40)[:, None, None]
    conf = np.ones((40, 17))
    conf[7, 3] = 0.0
    a, b = estimate_gravity(old, uv, conf), estimate_gravity(grown, uv, conf)
    np.testing.assert_array_equal(a.up, b.up)
    assert a.spread_deg == b.spread_deg
    with pytest.raises(ValueError, match="cannot grow"):
        with_appended_inputs(old.state_dict(), 2, 3)


def test_fine_tuning_from_a_version_2_file_grows_it_and_learns_the_new_inputs(tmp_path):
    lib = walking_library(3, 240, seed=3)
    old = GravityNet(SMALL)
    VT.fit_feature_statistics(old, VT._sampler(lib, VT.ViewTrainConfig().cameras, seed=0), batches=2, batch_size=4)
    save_gravity(old, tmp_path / "v2.pt")
    cfg = VT.ViewTrainConfig(steps=6, batch_size=4, lr=1e-3, checkpoint_every=3, seed=0)
    net = VT.train(lib, tmp_path / "run", cfg, ViewNetConfig(channels=16, dilations=(1, 2), features=4),
                   log=lambda s: None, init_from=tmp_path / "v2.pt", task=VT.TASKS["gravity"])
    assert net.config.features == 4
    new_inputs = net.body[0][0].weight[:, NUM_FEATURES[2]:]
    assert float(new_inputs.detach().abs().sum()) > 0  # off zero after training
    again = load_gravity(tmp_path / "run" / "gravity.pt")
    assert again.config.features == 4
