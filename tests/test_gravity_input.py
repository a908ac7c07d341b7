"""A MotioNet that also reads the camera's up (input features version 3): the features, the
simulated estimate error of training, a warm start from a version-2 network that keeps its
function exactly, training, and inference handing the network the gravity estimate (and the
mirror image its mirrored up)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from model import checkpoint as CK
from model.errors import InputError
from model.gravity import GravityEstimate
from model.inference import Predictor
from model.network import MotioNet, NetworkConfig, with_appended_features
from model.preprocess import NUM_FEATURES, make_features, mirror_up
from model.sampler import Sampler
from model.synthetic import walking_library
from model.train import Trainer, TrainConfig, estimated_up

SMALL = dict(channels=32, stages=1, batch_size=4, steps_per_epoch=3, checkpoint_every=2, val_every=1)


@pytest.fixture(scope="module")
def library():
    return walking_library(3, 240, seed=1)


def test_version_3_features_are_version_2_with_the_up_appended_to_every_frame():
    torch.manual_seed(0)
    uv, conf = torch.randn(2, 10, 17, 2) * 0.1, torch.ones(2, 10, 17)
    up = torch.tensor([[0.0, 1.0, 0.0], [0.1, 0.9, 0.42]])
    v2, v3 = make_features(uv, conf, 2), make_features(uv, conf, 3, up)
    assert v3.shape == (2, NUM_FEATURES[3], 10) and NUM_FEATURES[3] == NUM_FEATURES[2] + 3
    assert torch.equal(v3[:, : NUM_FEATURES[2]], v2)
    assert torch.equal(v3[:, NUM_FEATURES[2]:], up[:, :, None].expand(2, 3, 10))
    with pytest.raises(ValueError, match="need the camera's up"):
        make_features(uv, conf, 3)
    np.testing.assert_array_equal(mirror_up(np.array([0.2, 0.9, 0.3])), [-0.2, 0.9, 0.3])


def test_simulated_estimate_error_has_the_asked_median_and_keeps_unit_length():
    gen = torch.Generator().manual_seed(0)
    up = torch.nn.functional.normalize(torch.randn(20000, 3), dim=-1)
    noisy = estimated_up(up, 4.0, gen)
    assert torch.allclose(noisy.norm(dim=-1), torch.ones(20000), atol=1e-6)
    angle = torch.rad2deg(torch.arccos((noisy * up).sum(-1).clamp(-1, 1)))
    assert abs(float(angle.median()) - 4.0) < 0.1
    # the error's direction is uniform about the true up: for one up, the mean points along it
    one = torch.tensor([[0.0, 0.8, 0.6]]).expand(20000, 3)
    mean = estimated_up(one, 4.0, gen).mean(0)
    assert float(torch.rad2deg(torch.arccos(mean / mean.norm() @ one[0]))) < 0.1
    assert torch.allclose(estimated_up(up, 0.0, gen), up, atol=1e-7)


def test_a_version_2_network_grown_to_version_3_computes_exactly_the_same(tmp_path, library):
    Trainer(TrainConfig(data=(), out=str(tmp_path / "base"), epochs=1, **SMALL), library=library).fit()
    base = CK.network_from_dict(CK.load_dict(tmp_path / "base" / "last.pt"))
    cfg = TrainConfig(data=(), out=str(tmp_path / "g"), epochs=1, init_from=str(tmp_path / "base" / "last.pt"),
                      features=3, **SMALL)
    grown = Trainer(cfg, library=library)
    grown.initialise_from(tmp_path / "base" / "last.pt")
    grown.net.eval()
    assert grown.net.reads_gravity and not base.reads_gravity
    b = grown.sampler.sample(2, frames=40)
    with torch.no_grad():
        for up in (b.up, torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])):
            for x, y in zip(base(b.uv, b.confidence), grown.net(b.uv, b.confidence, up)):
                assert torch.equal(x, y)
    # training moves the new input weights off zero, and the network then depends on the up
    grown.net.train()
    for _ in range(4):
        grown.train_step()
    grown.net.eval()
    w = grown.net.rotation.expand[0].weight[:, NUM_FEATURES[2]:NUM_FEATURES[3]]
    assert float(w.detach().abs().sum()) > 0
    with torch.no_grad():
        level = grown.net(b.uv, b.confidence, torch.tensor([[0.0, 1.0, 0.0]] * 2))[1]
        high = grown.net(b.uv, b.confidence, torch.tensor([[0.0, math.cos(0.8), math.sin(0.8)]] * 2))[1]
    assert not torch.equal(level, high)
    # a version-3 checkpoint resumes and reloads as version 3
    grown.save()
    again = CK.network_from_dict(CK.load_dict(tmp_path / "g" / "last.pt"))
    assert again.reads_gravity


def test_growing_refuses_what_it_cannot_grow():
    state = MotioNet(NetworkConfig(channels=8, stages=1)).state_dict()
    with pytest.raises(ValueError):
        with_appended_features(state, 2, 1)


class _Recorder(MotioNet):
    def encode(self, uv, confidence, up=None):
        self.seen_up = None if up is None else up.clone()
        return super().encode(uv, confidence, up)


def test_inference_hands_the_network_the_gravity_estimate_and_the_mirror_its_mirror():
    torch.manual_seed(1)
    net = _Recorder(NetworkConfig(channels=8, stages=1, features=3, dropout=0.0)).eval()
    pred = Predictor(net, refine=None)
    uv = np.random.default_rng(0).normal(0, 0.05, (30, 17, 2))
    conf = np.ones((30, 17))
    g = GravityEstimate.from_up(np.array([0.1, 0.8, 0.59]))
    out = pred.predict_normalised(uv, conf, gravity=g)
    np.testing.assert_allclose(net.seen_up.numpy(), np.stack([g.up, mirror_up(g.up)]), atol=1e-6)
    # another estimate gives another motion; a view's own up overrides the estimate
    other = pred.predict_normalised(uv, conf, gravity=GravityEstimate.from_up(np.array([0.0, 1.0, 0.0])))
    assert not np.allclose(out[1], other[1])
    pred.predict_normalised(uv, conf, gravity=g, view_up=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(net.seen_up.numpy()[0], [0.0, 0.0, 1.0], atol=1e-6)
    # with no estimate and no gravity network there is nothing to hand it
    with pytest.raises(InputError, match="reads the camera's up"):
        pred.predict_normalised(uv, conf)


def test_loading_a_gravity_reading_network_needs_a_gravity_network(tmp_path, monkeypatch):
    import model.inference as I

    net = MotioNet(NetworkConfig(channels=8, stages=1, features=3))
    path = tmp_path / "v3.pt"
    CK.export_weights({"network_config": net.config.to_dict(), "model": net.state_dict()}, path)
    monkeypatch.setattr(I, "DEFAULT_GRAVITY_WEIGHTS", tmp_path / "not_installed.pt")
    with pytest.raises(InputError, match="no gravity network") as info:
        I.load_predictor(path, high_view_weights="none")
    assert "v3.pt" in str(info.value)


def test_the_onnx_backend_runs_a_gravity_reading_network_as_torch_does(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("MOTIONET_CACHE", str(tmp_path))
    torch.manual_seed(2)
    net = MotioNet(NetworkConfig(channels=8, stages=1, features=3, dropout=0.0)).eval()
    uv = np.random.default_rng(1).normal(0, 0.05, (40, 17, 2))
    conf = np.ones((40, 17))
    g = GravityEstimate.from_up(np.array([0.0, 0.77, 0.64]))
    ref = Predictor(net, refine=None, backend="torch").predict_normalised(uv, conf, gravity=g)
    onnx = Predictor(net, refine=None, backend="onnx")
    got = onnx.predict_normalised(uv, conf, gravity=g)
    assert onnx.last_backend == "onnx"
    for a, b in zip(ref, got):
        np.testing.assert_allclose(a, b, atol=1e-4)
